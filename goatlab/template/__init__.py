"""The rigged Saanen template, built from code (no goat asset can be downloaded): the seed paper's
41-joint doe with an udder, its surface, skinning weights, landmarks and initial shape space.

- :mod:`goatlab.template.anatomy`: anatomical shape factors of a doe and their spread in a herd;
- :mod:`goatlab.template.body_plan`: joint positions, surface primitives and landmark probes for an anatomy;
- :mod:`goatlab.template.primitives`: signed-distance primitives with local coordinates;
- :mod:`goatlab.template.surface`: the smooth union of the primitives, meshed, decimated and subdivided;
- :mod:`goatlab.template.rig`: skinning weights, the joint regressor, part labels, surface points;
- :mod:`goatlab.template.morph`: the template morphed to another anatomy (other goats, same topology);
- :mod:`goatlab.template.rebind`: rebinding the rig after its joints moved (the rig editor), versioned saving;
- :mod:`goatlab.template.build`: the whole build, from a seed, into a model file (``goatlab template``).
"""
