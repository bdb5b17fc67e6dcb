"""The calibration target: a ChArUco board or a plain chessboard.

Board frame (OpenCV's, for both kinds): x along the first axis of the squares (`--squares X`),
y along the second, z = x cross y, which points *into* the printed face. Object points are
the inner corners, corner 0 at the origin, numbered row by row as OpenCV numbers them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

BOARD_KINDS = ("charuco", "chessboard")
MIN_CORNERS = 6
"""Fewest detected corners for a view to count (a pose from fewer is not trustworthy)."""


class BoardError(ValueError):
    """Invalid board settings."""


def parse_squares(text: str) -> tuple[int, int]:
    """'7x5' -> (7, 5) squares."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 2 or int(m.group(2)) < 2 or int(m.group(1)) * int(m.group(2)) < 6:
        raise BoardError(f"--squares: expected COLSxROWS with at least 2x3 squares, e.g. 7x5, got {text!r}")
    return int(m.group(1)), int(m.group(2))


@dataclass(frozen=True)
class Board:
    """Board settings (metres) and its OpenCV detector."""

    kind: str = "charuco"
    squares: tuple[int, int] = (7, 5)
    square_size: float = 0.08
    marker_size: float = 0.06
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False  # ChArUco layout of OpenCV < 4.6 (even row counts differ)

    def __post_init__(self) -> None:
        if self.kind not in BOARD_KINDS:
            raise BoardError(f"--board: expected one of {list(BOARD_KINDS)}, got {self.kind!r}")
        if not (self.square_size > 0 and np.isfinite(self.square_size)):
            raise BoardError(f"--square-size: expected metres > 0, got {self.square_size}")
        if self.kind == "charuco":
            if not 0 < self.marker_size < self.square_size:
                raise BoardError(
                    f"--marker-size: expected metres in (0, square size "
                    f"{self.square_size:g}), got {self.marker_size}"
                )
            names = [n for n in dir(cv2.aruco) if n.startswith("DICT_")]
            if self.dictionary not in names:
                raise BoardError(
                    f"--dictionary: {self.dictionary!r} is not an OpenCV "
                    f"predefined dictionary ({', '.join(sorted(names))})"
                )
            cap = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
            need = self.squares[0] * self.squares[1] // 2
            if need > cap:
                raise BoardError(
                    f"--dictionary {self.dictionary} holds {cap} markers; a "
                    f"{self.squares[0]}x{self.squares[1]} ChArUco board needs {need}"
                )

    # --- description ----------------------------------------------------------------------
    def describe(self) -> str:
        """The settings as the command-line options that give them."""
        sq = (
            f"--board {self.kind} --squares {self.squares[0]}x{self.squares[1]} "
            f"--square-size {self.square_size:g}"
        )
        if self.kind == "charuco":
            sq += f" --marker-size {self.marker_size:g} --dictionary {self.dictionary}"
            sq += " --legacy-pattern" if self.legacy else ""
        return sq

    @property
    def inner(self) -> tuple[int, int]:
        """Inner corners along x and y."""
        return self.squares[0] - 1, self.squares[1] - 1

    @property
    def num_corners(self) -> int:
        return self.inner[0] * self.inner[1]

    @property
    def size(self) -> tuple[float, float]:
        """Printed size of the squares' area in metres (x, y)."""
        return self.squares[0] * self.square_size, self.squares[1] * self.square_size

    def object_points(self) -> np.ndarray:
        """(N, 3) inner corners in the board frame, corner 0 at the origin."""
        nx, ny = self.inner
        j, i = np.mgrid[0:ny, 0:nx]
        return np.stack(
            [i.ravel() * self.square_size, j.ravel() * self.square_size, np.zeros(nx * ny)], axis=1
        )

    @property
    def corner0(self) -> np.ndarray:
        """Corner 0 in the coordinates of the printed sheet (origin: its outer top-left)."""
        return np.array([self.square_size, self.square_size, 0.0])

    # --- OpenCV -----------------------------------------------------------------------------
    def charuco(self) -> Any:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard(self.squares, self.square_size, self.marker_size, d)
        board.setLegacyPattern(self.legacy)
        return board

    def detector(self) -> Detector:
        return Detector(self)

    def image(self, px_per_square: int) -> np.ndarray:
        """The squares' area as a grey uint8 image, `px_per_square` pixels a square (pixel
        (u, v) covers sheet x in [u, u+1) / px_per_square * square_size)."""
        w, h = self.squares[0] * px_per_square, self.squares[1] * px_per_square
        if self.kind == "charuco":
            return np.asarray(self.charuco().generateImage((w, h), marginSize=0, borderBits=1))
        j, i = np.mgrid[0:h, 0:w] // px_per_square
        # OpenCV's chessboard convention: the top-left square is black.
        return np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)


@dataclass
class Detection:
    """Corners of one view: ids (N,) into Board.object_points, pixels (N, 2)."""

    ids: np.ndarray
    corners: np.ndarray


class Detector:
    """Finds the board's inner corners in a grey image (sub-pixel)."""

    def __init__(self, board: Board) -> None:
        self.board = board
        if board.kind == "charuco":
            params = cv2.aruco.CharucoParameters()
            params.tryRefineMarkers = True
            self._charuco = cv2.aruco.CharucoDetector(board.charuco(), params)

    def __call__(self, gray: np.ndarray) -> Detection | None:
        if gray.ndim == 3:
            gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
        if self.board.kind == "charuco":
            corners, ids, _, _ = self._charuco.detectBoard(gray)
            if ids is None or len(ids) < MIN_CORNERS:
                return None
            # detectBoard refines the corners sub-pixel itself (a second cornerSubPix pass
            # doubles the error on rendered views)
            return Detection(
                np.asarray(ids).ravel().astype(int), np.asarray(corners, np.float64).reshape(-1, 2)
            )
        flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
        ok, corners = cv2.findChessboardCornersSB(gray, self.board.inner, flags=flags)
        if not ok or corners is None:
            return None
        return Detection(np.arange(self.board.num_corners), np.asarray(corners, np.float64).reshape(-1, 2))
