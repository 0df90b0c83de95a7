"""Transfer functions from ParaView presets (JSON) and Inviwo .itf files, mapped like the volume."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lfnet.io.intensity import IntensityMapping
from lfnet.transfer import TransferFunction

CT = IntensityMapping.ct()


def write_json(path, doc):
    path.write_text(json.dumps(doc))
    return path


def test_paraview_preset_in_hu_stays_in_hu(tmp_path):
    rgb = [-1000, 0, 0, 0, 0, 1, 0, 0, 1000, 1, 1, 1]
    opa = [-1000, 0, 0.5, 0, 0, 0.2, 0.5, 0, 1000, 1, 0.5, 0]
    p = write_json(tmp_path / "ct.json", [{"Name": "my ct", "ColorSpace": "RGB", "RGBPoints": rgb, "Points": opa}])
    tf = TransferFunction.from_file(p, mapping=CT)
    assert tf.name == "my ct"
    hu = np.array([-1024.0, -1000.0, -500.0, -250.0, 0.0, 300.0, 1000.0, 2000.0])
    got = tf(CT(hu))
    exp_rgb = np.stack([np.interp(hu, [-1000, 0, 1000], c) for c in ([0, 1, 1], [0, 0, 1], [0, 0, 1])], axis=1)
    exp_a = np.interp(hu, [-1000, 0, 1000], [0, 0.2, 1])
    np.testing.assert_allclose(got[:, :3], exp_rgb, atol=2e-6)
    np.testing.assert_allclose(got[:, 3], exp_a, atol=2e-6)


def test_points_outside_the_window_are_cut_exactly(tmp_path):
    """A preset spanning −3024…3071 HU and beyond: the TF at the window ends is the data TF's value there."""
    rgb = [-3024, 0, 0, 0, 4000, 1, 1, 1]
    opa = [-3024, 0.0, 0.5, 0, 4000, 1.0, 0.5, 0]
    tf = TransferFunction.from_file(write_json(tmp_path / "w.json", {"RGBPoints": rgb, "Points": opa}), mapping=CT)
    ends = tf(np.array([0.0, 1.0]))
    np.testing.assert_allclose(ends[:, 3], (np.array([-1024.0, 3071.0]) + 3024) / 7024, atol=1e-9)
    assert tf.positions.tolist() == [0.0, 1.0]


def test_midpoint_and_sharpness(tmp_path):
    step = {"RGBPoints": [0, 1, 1, 1, 1, 1, 1, 1], "Points": [0, 0, 0.5, 1.0, 1, 1, 0.5, 0]}
    tf = TransferFunction.from_file(write_json(tmp_path / "s.json", step))
    a = tf(np.array([0.2, 0.45, 0.55, 0.9]))[:, 3]
    assert a[0] == 0 and a[1] == 0 and a[2] == 1 and a[3] == 1  # sharpness 1: a step at the midpoint
    mid = {"RGBPoints": [0, 1, 1, 1, 1, 1, 1, 1], "Points": [0, 0, 0.25, 0.0, 1, 1, 0.5, 0]}
    tf = TransferFunction.from_file(write_json(tmp_path / "m.json", mid))
    assert tf(np.array([0.25]))[0, 3] == pytest.approx(0.5, abs=1e-3)  # half way at the midpoint
    assert tf(np.array([0.625]))[0, 3] == pytest.approx(0.75, abs=1e-3)


def test_diverging_and_other_colour_spaces(tmp_path):
    cool, warm = [0.230, 0.299, 0.754], [0.706, 0.016, 0.150]
    doc = {"ColorSpace": "Diverging", "RGBPoints": [0, *cool, 1, *warm]}
    tf = TransferFunction.from_file(write_json(tmp_path / "d.json", doc))
    np.testing.assert_allclose(tf(np.array([0.5]))[0, :3], [0.865, 0.865, 0.865], atol=0.02)  # Moreland's white
    np.testing.assert_allclose(tf(np.array([0.0, 1.0]))[:, :3], [cool, warm], atol=1e-6)
    # no Points: ParaView's default ramp 0 → 1 over the colour range
    np.testing.assert_allclose(tf(np.array([0.0, 0.5, 1.0]))[:, 3], [0.0, 0.5, 1.0], atol=1e-9)
    hsv = {"ColorSpace": "HSV", "RGBPoints": [0, 1, 0, 0, 1, 0, 0, 1]}  # red → blue the short way (via magenta)
    tf = TransferFunction.from_file(write_json(tmp_path / "h.json", hsv))
    np.testing.assert_allclose(tf(np.array([0.5]))[0, :3], [1, 0, 1], atol=0.05)
    lab = {"ColorSpace": "Lab", "RGBPoints": [0, 0, 0, 0, 1, 1, 1, 1]}
    tf = TransferFunction.from_file(write_json(tmp_path / "l.json", lab))
    assert 0.4 < tf(np.array([0.5]))[0, 0] < 0.5  # L* = 50 is sRGB ≈ 0.466, not 0.5


def test_rescale_and_preset_lists(tmp_path):
    doc = [{"Name": "no points here"}, {"Name": "grey", "RGBPoints": [0, 0, 0, 0, 1000, 1, 1, 1]}]
    p = write_json(tmp_path / "g.json", doc)
    tf = TransferFunction.from_file(p, rescale=True)
    assert tf.name == "grey"
    np.testing.assert_allclose(tf(np.array([0.25]))[0], [0.25, 0.25, 0.25, 0.25], atol=1e-9)
    tf = TransferFunction.from_file(p, mapping=IntensityMapping("percentile", 0.0, 2000.0))  # 1000 is half way
    np.testing.assert_allclose(tf(np.array([0.25, 0.75]))[:, 0], [0.5, 1.0], atol=1e-9)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("{not json", "invalid JSON"),
        (json.dumps({"Points": [0, 0, 0.5, 0]}), "no ParaView preset with RGBPoints"),
        (json.dumps({"RGBPoints": [0, 1, 1]}), "flat list of 4-tuples"),
        (json.dumps({"RGBPoints": [0, 2, 0, 0, 1, 0, 0, 0]}), r"colours must lie in \[0, 1\]"),
        (json.dumps({"RGBPoints": [1, 0, 0, 0, 0, 0, 0, 0]}), "non-decreasing"),
        (json.dumps({"RGBPoints": [0, 0, 0, 0, 1, 1, 1, 1], "ColorSpace": "Weird"}), "unsupported ColorSpace"),
        (json.dumps({"RGBPoints": ["a", 0, 0, 0]}), "non-numbers"),
    ],
)
def test_bad_paraview_files(tmp_path, content, match):
    (tmp_path / "bad.json").write_text(content)
    with pytest.raises(ValueError, match=match) as err:
        TransferFunction.from_file(tmp_path / "bad.json")
    assert "bad.json" in str(err.value) and "\n" not in str(err.value)


ITF_V3 = """<?xml version="1.0" encoding="UTF-8" ?>
<InviwoWorkspace version="3">
    <maskMin content="{lo}" />
    <maskMax content="{hi}" />
    <type content="{type}" />
    <Points>
        <Point><pos content="{p0}" /><rgba x="1" y="0" z="0" w="0" /></Point>
        <Point><pos content="{p1}" /><rgba x="0" y="0" z="1" w="0.8" /></Point>
    </Points>
</InviwoWorkspace>
"""


def test_inviwo_relative_positions_are_normalised_intensity(tmp_path):
    p = tmp_path / "rel.itf"
    p.write_text(ITF_V3.format(lo=0, hi=1, type=0, p0=0.2, p1=0.6))
    tf = TransferFunction.from_file(p, mapping=CT)  # relative: the mapping does not apply
    np.testing.assert_allclose(tf(np.array([0.1, 0.4, 0.8])), [[1, 0, 0, 0], [0.5, 0, 0.5, 0.4], [0, 0, 1, 0.8]],
                               atol=1e-9)  # fmt: skip
    assert tf.name == "rel"


def test_inviwo_absolute_positions_go_through_the_mapping(tmp_path):
    p = tmp_path / "abs.itf"
    p.write_text(ITF_V3.format(lo=-1e30, hi=1e30, type=1, p0=100, p1=500))
    tf = TransferFunction.from_file(p, mapping=CT)
    hu = np.array([0.0, 300.0, 800.0])
    np.testing.assert_allclose(tf(CT(hu))[:, 3], [0.0, 0.4, 0.8], atol=1e-5)


def test_inviwo_mask_zeroes_opacity_outside(tmp_path):
    p = tmp_path / "mask.itf"
    p.write_text(ITF_V3.format(lo=0.3, hi=0.5, type=0, p0=0.0, p1=1.0))
    tf = TransferFunction.from_file(p)
    got = tf(np.array([0.29, 0.31, 0.4, 0.49, 0.51]))
    np.testing.assert_allclose(got[:, 3], [0.0, 0.248, 0.32, 0.392, 0.0], atol=1e-9)
    np.testing.assert_allclose(got[2, :3], [0.6, 0, 0.4], atol=1e-9)  # colour unchanged inside


def test_inviwo_newer_and_older_layouts(tmp_path):
    newer = """<?xml version="1.0" ?>
<InviwoTransferFunction version="1">
  <maskMin content="0" /><maskMax content="1" /><type content="0" />
  <TFPrimitives>
    <TFPrimitive><pos content="1" /><rgba x="1" y="1" z="1" w="1" /></TFPrimitive>
    <TFPrimitive><pos content="0" /><rgba x="0" y="0" z="0" w="0" /></TFPrimitive>
  </TFPrimitives>
</InviwoTransferFunction>"""
    (tmp_path / "n.itf").write_text(newer)
    np.testing.assert_allclose(TransferFunction.from_file(tmp_path / "n.itf")(np.array([0.25]))[0], [0.25] * 4)
    older = """<?xml version="1.0" ?>
<InviwoWorkspace version="2">
  <maskMin content="0" /><maskMax content="1" />
  <dataPoints>
    <point><pos x="0" y="0" /><rgba x="0" y="0" z="0" w="0" /></point>
    <point><pos x="1" y="1" /><rgba x="0" y="1" z="0" w="1" /></point>
  </dataPoints>
</InviwoWorkspace>"""
    (tmp_path / "o.itf").write_text(older)
    np.testing.assert_allclose(TransferFunction.from_file(tmp_path / "o.itf")(np.array([0.5]))[0], [0, 0.5, 0, 0.5])


BAD_POINT = (
    '<InviwoWorkspace><Points><Point><pos content="{pos}"/><rgba x="0" y="0" z="0" w="0"/></Point></Points>'
    "</InviwoWorkspace>"
)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("<InviwoWorkspace><Points>", "XML error"),
        ("<Workspace />", "root element <Workspace>"),
        ('<InviwoWorkspace version="3"><Points /></InviwoWorkspace>', "no transfer-function points"),
        (BAD_POINT.format(pos="x"), "non-numeric"),
        (BAD_POINT.format(pos="2"), r"relative positions must lie in \[0, 1\]"),
        ('<InviwoWorkspace><Points><Point><pos content="0.5"/></Point></Points></InviwoWorkspace>', "lacks"),
    ],
)
def test_bad_inviwo_files(tmp_path, content, match):
    (tmp_path / "bad.itf").write_text(content)
    with pytest.raises(ValueError, match=match) as err:
        TransferFunction.from_file(tmp_path / "bad.itf")
    assert "bad.itf" in str(err.value) and "\n" not in str(err.value)


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        TransferFunction.from_file(tmp_path / "nope.json")
    (tmp_path / "tf.txt").write_text("0 0 0 0")
    with pytest.raises(ValueError, match="unsupported transfer-function file"):
        TransferFunction.from_file(tmp_path / "tf.txt")
