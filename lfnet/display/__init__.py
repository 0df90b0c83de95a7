"""Outputs for people and devices: Looking Glass quilts (:mod:`.looking_glass`), the self-contained
``viewer.html`` (:mod:`.viewer`) and the transfer-function strip ``tf.png`` (:mod:`.tf_preview`)."""
