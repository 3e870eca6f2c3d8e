"""Fitting the goat model to data: rigid alignment, scan registration, single-view RGBD fitting, the
learned shape space and batch runs.

The modules, from the ground up:

- :mod:`~goatlab.fit.rigid`: similarity alignment of point sets (Umeyama).
- :mod:`~goatlab.fit.stages`: a fit's stages as data, the stage files, and the default schedules
  (registration; single view: cold, tracking, recovery).
- :mod:`~goatlab.fit.adam`: Adam without importing ``torch._dynamo``.
- :mod:`~goatlab.fit.optimise`: the free parameters (``FitParams``) and the generic stage loop.
- :mod:`~goatlab.fit.losses`: data and regularisation terms shared by both fits.
- :mod:`~goatlab.fit.priors`: joint limits, the shape prior, collisions between body parts.
- :mod:`~goatlab.fit.quality`: the bands that grade a fit good, poor or failed.
- :mod:`~goatlab.fit.placement`: where the camera stood, and the placement benchmark's warnings.
- :mod:`~goatlab.fit.fit_dir`: the fit folder that ``register`` and ``fit-rgbd`` write.
- :mod:`~goatlab.fit.result`: what the fitters return (``ModelFit``, ``RGBDFit``).
- :mod:`~goatlab.fit.register`: registration to a fused scan from clicked landmarks.
- :mod:`~goatlab.fit.assist`: assisted annotation (the remaining landmarks proposed on the scan).
- :mod:`~goatlab.fit.subset`: the model evaluated on a vertex subset, for single-view speed.
- :mod:`~goatlab.fit.keypoints2d`: 2D keypoints of a frame (detector interface, ``keypoints.json``).
- :mod:`~goatlab.fit.observation`: a depth frame prepared for a single-view fit (cold or tracked).
- :mod:`~goatlab.fit.frame_terms`: the single-view energy of one frame.
- :mod:`~goatlab.fit.start`: where a single-view fit starts (heading guess, initial and warm starts).
- :mod:`~goatlab.fit.gauss_newton`: Levenberg-Marquardt pose steps for tracking.
- :mod:`~goatlab.fit.uncertainty`: the measurements' standard deviation of a single-view fit.
- :mod:`~goatlab.fit.rgbd`: the single-view fitter (``FrameFitter``): cold fit, tracking step, recovery.
- :mod:`~goatlab.fit.joint`: one shape fitted to a sequence's keyframes.
- :mod:`~goatlab.fit.sequence`: a sequence of frames fitted (tracking, then the joint shape).
- :mod:`~goatlab.fit.shape_space`: a shape space learned from registrations.
- :mod:`~goatlab.fit.batch`: resumable parallel batches of fits (Dask).
"""
