"""``lfnet-serve``: live exploration in the browser (DESIGN §6, docs/serve.md).

:mod:`~lfnet.serve.protocol` checks the client's messages, :mod:`~lfnet.serve.scene` renders a view state in
three stages (warp, refined, exact), :mod:`~lfnet.serve.session` schedules them per client (latest wins),
:mod:`~lfnet.serve.encode` turns a light field into a quilt image, :mod:`~lfnet.serve.app` is the ASGI app and
:mod:`~lfnet.serve.run` the command. The package depends on :mod:`lfnet.synthesis`, never the reverse.
"""
