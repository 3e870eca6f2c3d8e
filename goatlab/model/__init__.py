"""The parametric goat model: skeleton names, pure LBS functions, the model class and its file."""

from goatlab.model.goat_model import DEFAULT_MODEL_PATH, GoatModel, GoatOutput
from goatlab.model.model_file import MODEL_FORMAT, ModelData, load_model, save_model
from goatlab.model.skeleton import JOINT_NAMES, LANDMARK_NAMES, MEASUREMENT_KEYPOINT_NAMES, PARENTS, PART_NAMES

__all__ = [
    "DEFAULT_MODEL_PATH", "JOINT_NAMES", "LANDMARK_NAMES", "MEASUREMENT_KEYPOINT_NAMES", "MODEL_FORMAT",
    "PARENTS", "PART_NAMES", "GoatModel", "GoatOutput", "ModelData", "load_model", "save_model",
]  # fmt: skip
