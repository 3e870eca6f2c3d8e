"""The parametric goat model (the names are imported on first use: :mod:`goatlab.lazy`).

- :mod:`goatlab.model.skeleton`: joint, landmark and part names and the rig's topology;
- :mod:`goatlab.model.lbs`: pure, batched torch functions (shape blend, Rodrigues, skinning);
- :mod:`goatlab.model.goat_model`: :class:`GoatModel`, the ``nn.Module`` with its named output;
- :mod:`goatlab.model.model_file`: :class:`ModelData` and the ``.npz`` model file (breed priors included);
- :mod:`goatlab.model.detail_basis`: smooth, mirrored fields along the normals on the trunk, neck and
  upper legs (a single-view fit's detail stage), built once per model;
- :mod:`goatlab.model.pca`: the PCA shape space and the shape prior of a fit (population or breed);
- :mod:`goatlab.model.gltf`: skinned glTF export and import; :mod:`goatlab.model.gltf_animation`: a glTF
  file's animations sampled and its skinned mesh posed; :mod:`goatlab.model.poses`: example poses.
"""

from goatlab.lazy import lazy_names

_WHERE = {
    "DEFAULT_MODEL_PATH": "goat_model", "GoatModel": "goat_model", "GoatOutput": "goat_model",
    "MODEL_FORMAT": "model_file", "ModelData": "model_file", "load_model": "model_file", "save_model": "model_file",
    "JOINT_NAMES": "skeleton", "LANDMARK_NAMES": "skeleton", "MEASUREMENT_KEYPOINT_NAMES": "skeleton",
    "PARENTS": "skeleton", "PART_NAMES": "skeleton",
}  # fmt: skip
__all__ = sorted(_WHERE)
__getattr__, __dir__ = lazy_names(__name__, _WHERE)
