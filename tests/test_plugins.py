"""Plugins through entry points: the registry, the ONNX keypoint detector (on tiny models built here
with the onnx helper API), the Azure Kinect live source without pyk4a, and the keypoints.json file."""

from __future__ import annotations

import importlib.util
import json
from importlib.metadata import EntryPoint

import numpy as np
import pytest

from goatlab import plugins_registry
from goatlab.capture.sources import FrameSource
from goatlab.fit.keypoints2d import KEYPOINTS_FORMAT, KeypointDetector, Keypoints2D, read_keypoints, write_keypoints
from goatlab.io.errors import GoatlabInputError
from goatlab.model.skeleton import LANDMARK_NAMES
from goatlab.plugins_registry import PLUGIN_GROUP, available_plugins, load_plugin

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper  # noqa: E402

P = len(LANDMARK_NAMES)


def constant_model(path, output: np.ndarray, input_hw: tuple = (64, 48)) -> str:
    """An ONNX model whose output is ``output`` whatever the (1, 3, H, W) image (H, W may be names)."""
    image = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, *input_hw])
    result = helper.make_tensor_value_info("out", TensorProto.FLOAT, list(output.shape))
    constant = helper.make_tensor("c", TensorProto.FLOAT, output.shape, output.astype(np.float32).ravel())
    nodes = [
        helper.make_node("Constant", [], ["c"], value=constant),
        helper.make_node("ReduceMean", ["image"], ["m"], keepdims=0),  # a scalar: keeps the image an input in use
        helper.make_node("Constant", [], ["zero"], value=helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0])),
        helper.make_node("Mul", ["m", "zero"], ["m0"]),
        helper.make_node("Add", ["c", "m0"], ["out"]),
    ]
    model = helper.make_model(helper.make_graph(nodes, "constant", [image], [result]),
                              opset_imports=[helper.make_opsetid("", 17)])  # fmt: skip
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return str(path)


def test_registry_lists_and_loads_goatlabs_plugins(tmp_path) -> None:
    assert {"keypoints.onnx", "source.azure_kinect"} <= set(available_plugins())
    assert available_plugins("keypoints") == ["keypoints.onnx"]
    heat = np.zeros((1, P, 16, 12))
    detector = load_plugin("keypoints", "onnx", model_path=constant_model(tmp_path / "m.onnx", heat))
    assert isinstance(detector, KeypointDetector) and list(detector.names) == list(LANDMARK_NAMES)


def test_registry_refuses_missing_plugins_and_dependencies(monkeypatch) -> None:
    with pytest.raises(GoatlabInputError, match="no goatlab plugin 'keypoints.yolo' .*plugins: keypoints.onnx"):
        load_plugin("keypoints", "yolo")
    broken = EntryPoint("keypoints.broken", "goatlab_no_such_dependency.detector:Detector", PLUGIN_GROUP)
    real = plugins_registry.entry_points
    monkeypatch.setattr(plugins_registry, "entry_points", lambda group: [*real(group=group), broken])
    with pytest.raises(GoatlabInputError, match="'keypoints.broken' needs the Python module 'goatlab_no_such_dep"):
        load_plugin("keypoints", "broken")


def test_onnx_heatmaps_decode_to_their_peaks(tmp_path) -> None:
    rng = np.random.default_rng(0)
    hh, hw = 16, 12
    heat = np.full((1, P, hh, hw), 0.05)  # equal neighbours: no sub-pixel shift
    ys, xs = rng.integers(1, hh - 1, P), rng.integers(1, hw - 1, P)
    heat[0, np.arange(P), ys, xs] = np.linspace(0.5, 1.0, P)
    heat[0, 0, ys[0], xs[0] + 1] = 0.45  # a larger right neighbour: a quarter heatmap pixel to the right
    heat[0, 1] = 0.0
    heat[0, 1, 0, 0] = 1.7  # a peak in a corner (no neighbour on one side), confidence clipped to 1
    detector = load_plugin("keypoints", "onnx", model_path=constant_model(tmp_path / "heat.onnx", heat))
    image = rng.integers(0, 255, (256, 192, 3), dtype=np.uint8)  # 4x the input, 16x the heatmaps
    kp = detector(image)
    xs_f, ys_f = xs.astype(float), ys.astype(float)
    xs_f[0] += 0.25
    xs_f[1] = ys_f[1] = 0.0
    assert kp.uv == pytest.approx(np.stack([(xs_f + 0.5) * 16 - 0.5, (ys_f + 0.5) * 16 - 0.5], axis=1))
    assert kp.confidence[0] == pytest.approx(0.5) and kp.confidence[1] == 1.0
    assert kp.confidence[2:] == pytest.approx(np.linspace(0.5, 1.0, P)[2:])


def test_onnx_coordinates_output_and_free_input_size(tmp_path) -> None:
    coords = np.zeros((1, P, 3))
    coords[0, :, 0], coords[0, :, 1], coords[0, :, 2] = np.arange(P), 2 * np.arange(P), 0.8
    path = constant_model(tmp_path / "coords.onnx", coords, input_hw=("height", "width"))
    kp = load_plugin("keypoints", "onnx", model_path=path)(np.zeros((30, 40, 3), np.uint8))
    assert kp.uv == pytest.approx(coords[0, :, :2])  # fed at the image's own size: no scaling
    kp = load_plugin("keypoints", "onnx", model_path=path, input_size=(15, 20))(np.zeros((30, 40, 3), np.uint8))
    assert kp.uv == pytest.approx((coords[0, :, :2] + 0.5) * 2 - 0.5) and kp.confidence == pytest.approx(0.8)


def test_onnx_detector_refuses_bad_models_and_images(tmp_path) -> None:
    garbage = tmp_path / "garbage.onnx"
    garbage.write_bytes(b"not a model")
    with pytest.raises(GoatlabInputError, match="not an ONNX model ONNX Runtime can load"):
        load_plugin("keypoints", "onnx", model_path=garbage)
    with pytest.raises(GoatlabInputError, match="keypoint model not found"):
        load_plugin("keypoints", "onnx", model_path=tmp_path / "missing.onnx")
    wrong = load_plugin("keypoints", "onnx", model_path=constant_model(tmp_path / "w.onnx", np.zeros((1, 17, 3))))
    with pytest.raises(GoatlabInputError, match=r"output is \(1, 17, 3\), expected \(1, 32, h, w\)"):
        wrong(np.zeros((64, 48, 3), np.uint8))
    with pytest.raises(GoatlabInputError, match="uint8 RGB image"):
        wrong(np.zeros((64, 48), np.uint8))


@pytest.mark.skipif(importlib.util.find_spec("pyk4a") is not None, reason="pyk4a is installed here")
def test_live_azure_kinect_says_what_is_missing() -> None:
    from goatlab.plugins.pyk4a_source import AzureKinectSource  # imports without pyk4a

    with pytest.raises(GoatlabInputError, match=r"pyk4a and the Azure Kinect SDK are not installed"):
        load_plugin("source", "azure_kinect", device_id=0)
    protocol = [m for m in dir(FrameSource) if m in ("__iter__", "close", "__enter__", "__exit__")]
    assert len(protocol) == 4 and all(callable(getattr(AzureKinectSource, m)) for m in protocol)


def test_keypoints_file_round_trip(tmp_path) -> None:
    kp = Keypoints2D(("nose", "withers"), [[10.5, 20.0], [300.0, 100.25]], [0.9, 0.0])
    path = write_keypoints(tmp_path, kp)  # a frame folder: keypoints.json inside
    assert path.name == "keypoints.json" and json.loads(path.read_text())["format"] == KEYPOINTS_FORMAT
    back = read_keypoints(tmp_path)
    assert back.names == kp.names and np.array_equal(back.uv, kp.uv) and np.array_equal(back.confidence, kp.confidence)
    write_keypoints(path, kp)
    assert (tmp_path / "keypoints.prev.json").is_file()  # the replaced file is kept


def test_bad_keypoints_files_are_refused(tmp_path) -> None:
    entry = {"name": "nose", "uv": [1.0, 2.0], "confidence": 0.5}
    cases = {
        "not valid JSON": "{",
        "not a goatlab.keypoints2d/1 file": {"format": "goatlab.landmarks/1", "keypoints": []},
        "'keypoints' must be a list": {"format": KEYPOINTS_FORMAT, "keypoints": {}},
        "must have a name, uv and confidence": {"format": KEYPOINTS_FORMAT, "keypoints": [{"name": "nose"}]},
        "uv must be": {"format": KEYPOINTS_FORMAT, "keypoints": [{**entry, "uv": [1.0]}]},
        "confidences must lie in": {"format": KEYPOINTS_FORMAT, "keypoints": [{**entry, "confidence": 1.5}]},
        "names repeat": {"format": KEYPOINTS_FORMAT, "keypoints": [entry, entry]},
    }
    for i, (reason, content) in enumerate(cases.items()):
        path = tmp_path / f"k{i}.json"
        path.write_text(content if isinstance(content, str) else json.dumps(content))
        with pytest.raises(GoatlabInputError, match=reason) as e:
            read_keypoints(path)
        assert str(path) in str(e.value)
    with pytest.raises(GoatlabInputError, match="file not found"):
        read_keypoints(tmp_path / "missing.json")
