"""Synthetic goats and the data made of them, rendered with the capture simulator (:mod:`goatlab.capture.sim`).

Modules:

- :mod:`~goatlab.synth.herd`: a herd of female Saanen goats aged 6-18 months, each with individual detail;
- :mod:`~goatlab.synth.breeds`: body plans of other goat populations (a wider herd);
- :mod:`~goatlab.synth.sequences`: pose sequences of the paper's five categories;
- :mod:`~goatlab.synth.dataset`: the multi-view capture dataset ``goatlab synth`` writes (frames, scans, truth);
- :mod:`~goatlab.synth.recordings`: Azure Kinect recordings of the corridor rig (``goatlab synth OUT --mkv``);
- :mod:`~goatlab.synth.single_view`: single-view frames beside the corridor, and the synthetic walk that
  :func:`goatlab.capture.sources.open_source` opens as ``synthetic`` (the ``source.synthetic`` plugin);
- :mod:`~goatlab.synth.foreign`: a third-party quadruped mesh the shape space never saw, as a test goat.
- :mod:`~goatlab.synth.gltf_goat`: a third-party goat (Goat+motions by Pablo444, CC-BY 4.0) posed by its
  own animations, the held-out row of the single-view figures.
"""
