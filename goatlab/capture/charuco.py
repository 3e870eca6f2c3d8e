"""The ChArUco calibration board: its layout, its printed image, and finding it in an image (OpenCV's aruco).

Board frame (OpenCV's): origin at the pattern's top-left corner as printed, x along the columns, y
down the rows, z into the board, metres; the printed face looks toward -z. The pattern sits on a
plate with a white margin (:attr:`BoardSpec.margin`), the quiet zone the marker detector needs.

:func:`detect_board` finds the chessboard corners (sub-pixel, OpenCV's ``CharucoDetector``) in an 8-bit
or 16-bit grey image (an Azure Kinect IR image: its values are stretched to 8 bits first) and
:func:`board_pose` solves the board's pose in the camera from them (``cv2.solvePnP``).
"""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from goatlab import tolerances as tol
from goatlab.capture.cameras import Intrinsics

MIN_CORNERS = 6  # fewer detected corners give no reliable pose


@dataclasses.dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board.

    Attributes:
        squares: (columns, rows) of chessboard squares.
        square: side of a square, metres; marker: side of an ArUco marker, metres.
        dictionary: OpenCV's predefined dictionary name (``cv2.aruco.DICT_...``).
        margin: white border of the plate around the pattern, metres.
    """

    squares: tuple[int, int] = (5, 7)
    square: float = 0.10
    marker: float = 0.075
    dictionary: str = "DICT_4X4_50"
    margin: float = 0.03

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) of the pattern, metres."""
        return self.squares[0] * self.square, self.squares[1] * self.square

    def to_json(self) -> dict:
        return {
            "squares": list(self.squares),
            "square_m": self.square,
            "marker_m": self.marker,
            "dictionary": self.dictionary,
            "margin_m": self.margin,
        }


@functools.lru_cache(maxsize=4)
def cv_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    """The OpenCV board of ``spec``."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard(spec.squares, spec.square, spec.marker, dictionary)


def board_corners(spec: BoardSpec) -> np.ndarray:
    """(N, 3) float, the inner chessboard corners in the board frame, metres (index = ChArUco id)."""
    return np.asarray(cv_board(spec).getChessboardCorners(), dtype=np.float64)


def board_image(spec: BoardSpec, pixels_per_metre: float = 2000.0) -> np.ndarray:
    """(H, W) uint8 image of the printed plate (pattern and margin), ``pixels_per_metre`` resolution;
    pixel (u, v) covers board coordinates ((u + 0.5) / ppm - margin, (v + 0.5) / ppm - margin)."""
    w, h = spec.size
    pattern = cv_board(spec).generateImage(
        (int(round(w * pixels_per_metre)), int(round(h * pixels_per_metre))), marginSize=0, borderBits=1
    )
    m = int(round(spec.margin * pixels_per_metre))
    return cv2.copyMakeBorder(pattern, m, m, m, m, cv2.BORDER_CONSTANT, value=255)


@dataclasses.dataclass(frozen=True)
class BoardDetection:
    """The board found in one image.

    Attributes:
        ids: (N,) int, ChArUco corner ids.
        image_points: (N, 2) float, their pixel positions (pixel centres at integers).
        board_points: (N, 3) float, the same corners in the board frame, metres.
    """

    ids: np.ndarray
    image_points: np.ndarray
    board_points: np.ndarray


def to_8bit(image: np.ndarray) -> np.ndarray:
    """A grey image stretched to uint8 between its 1st and 99.5th percentiles of the non-zero pixels."""
    if image.dtype == np.uint8:
        return image
    valid = image[image > 0]
    if valid.size == 0:
        return np.zeros(image.shape, np.uint8)
    lo, hi = np.percentile(valid, [1.0, 99.5])
    scaled = (image.astype(np.float32) - lo) * (255.0 / max(hi - lo, tol.UNIT))
    return np.clip(scaled, 0, 255).astype(np.uint8)


def detect_board(image: np.ndarray, spec: BoardSpec) -> BoardDetection | None:
    """The board's corners in a grey image (uint8, or uint16 IR), None when fewer than
    :data:`MIN_CORNERS` are found or they lie on one line."""
    board = cv_board(spec)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.CharucoDetector(board, cv2.aruco.CharucoParameters(), params)
    corners, ids, _, _ = detector.detectBoard(to_8bit(image))
    if ids is None or len(ids) < MIN_CORNERS:
        return None
    ids = ids.reshape(-1).astype(np.int64)
    if board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
        return None
    return BoardDetection(ids, corners.reshape(-1, 2).astype(np.float64), board_corners(spec)[ids])


def board_pose(detection: BoardDetection, intrinsics: Intrinsics) -> np.ndarray | None:
    """(4, 4) board-to-camera transform from a detection (pinhole ``intrinsics``, no distortion:
    the reader undistorts IR images), or None when PnP fails."""
    ok, rvec, tvec = cv2.solvePnP(
        detection.board_points, detection.image_points, intrinsics.matrix, None, flags=cv2.SOLVEPNP_IPPE
    )
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(
        detection.board_points, detection.image_points, intrinsics.matrix, None, rvec, tvec
    )
    pose = np.eye(4)
    pose[:3, :3] = cv2.Rodrigues(rvec)[0]
    pose[:3, 3] = tvec.reshape(3)
    return pose
