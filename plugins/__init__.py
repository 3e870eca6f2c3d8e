"""Optional goatlab extensions (installed as ``goatlab.plugins``): camera sources, keypoint detectors.

Discovered when present, never required; the library never imports them.
"""
