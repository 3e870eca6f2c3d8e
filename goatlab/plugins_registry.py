"""Optional extensions found through Python entry points, so the library never imports them.

A plugin is an entry point of the group ``goatlab.plugins`` named ``<kind>.<name>`` whose object is
a factory (a class or function) taking keyword options. goatlab's own (``pyproject.toml``): two installed
with it from ``plugins/`` as ``goatlab.plugins``, and the synthetic walk of :mod:`goatlab.synth`, which
:mod:`goatlab.capture` reaches this way rather than importing the simulator::

    [project.entry-points."goatlab.plugins"]
    "keypoints.onnx" = "goatlab.plugins.onnx_keypoints:OnnxKeypointDetector"    # a KeypointDetector
    "source.azure_kinect" = "goatlab.plugins.pyk4a_source:AzureKinectSource"    # a FrameSource
    "source.azure_kinect_rig" = "goatlab.plugins.pyk4a_source:open_kinect_rig"  # camera -> FrameSource
    "source.synthetic" = "goatlab.synth.single_view:SyntheticWalk"              # a FrameSource

Kinds: ``keypoints`` (:class:`goatlab.fit.keypoints2d.KeypointDetector`) and ``source``
(:class:`goatlab.capture.sources.FrameSource`). Another package adds plugins by declaring entry points
in the same group.
"""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points
from typing import Any

from goatlab.io.errors import GoatlabInputError

PLUGIN_GROUP = "goatlab.plugins"


def available_plugins(kind: str | None = None) -> list[str]:
    """Installed plugins as ``kind.name``, sorted; only those of ``kind`` when given."""
    names = sorted(ep.name for ep in entry_points(group=PLUGIN_GROUP))
    return [n for n in names if kind is None or n.split(".", 1)[0] == kind]


def load_plugin(kind: str, name: str, **options: Any) -> Any:
    """Create the plugin ``kind.name`` with ``options`` (its factory's keyword arguments).

    Raises:
        GoatlabInputError: no such plugin (the message lists the installed ones of that kind), or a
            module it needs is not installed; the plugin's own refusals (a missing device SDK, a bad
            model file) come through as it raises them.
    """
    key = f"{kind}.{name}"
    found: dict[str, EntryPoint] = {ep.name: ep for ep in entry_points(group=PLUGIN_GROUP)}
    if key not in found:
        installed = ", ".join(available_plugins(kind)) or "none"
        raise GoatlabInputError(f"no goatlab plugin {key!r} (installed {kind} plugins: {installed})")
    try:
        factory = found[key].load()
    except ModuleNotFoundError as e:
        raise GoatlabInputError(
            f"plugin {key!r} needs the Python module {e.name!r}, which is not installed"
        ) from None
    return factory(**options)
