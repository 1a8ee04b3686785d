"""A ChArUco calibration board: its spec, its geometry and its printable image.

A board is given on the command line as ``charuco:COLSxROWS,SQUARE_MM,MARKER_MM,DICT``, e.g.
``charuco:9x7,30,22,DICT_4X4_50``: COLS × ROWS chessboard squares of SQUARE_MM, ArUco markers of
MARKER_MM in the white squares, from OpenCV's predefined dictionary DICT (``DICT_`` may be left out).

The board frame is OpenCV's: its origin at the outer corner of the first square (the top-left of the
printed image), x along the columns, y along the rows, z into the board. Lying face up on a table, its z
axis points down. The simulator renders ``image()`` and the calibration detects it with the same board
object, so both agree on the pattern (OpenCV ≥ 4.6's layout for even row counts).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from vtloc.frontends.core.errors import ConfigError

_SPEC = re.compile(r"^charuco:(\d+)x(\d+),([0-9.]+),([0-9.]+),([A-Za-z0-9_]+)$")


def dictionary_names() -> list[str]:
    """The predefined ArUco dictionaries OpenCV knows, e.g. ``DICT_4X4_50``."""
    import cv2

    return sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n.upper() == n)


@dataclass(frozen=True)
class BoardSpec:
    """COLS × ROWS squares of ``square_mm``, markers of ``marker_mm``, from ArUco dictionary ``dictionary``."""

    cols: int
    rows: int
    square_mm: float
    marker_mm: float
    dictionary: str

    def __post_init__(self):
        if self.cols < 3 or self.rows < 3:
            raise ConfigError(f"board: need at least 3x3 squares, got {self.cols}x{self.rows}")
        if not 0 < self.marker_mm < self.square_mm:
            raise ConfigError(f"board: the marker ({self.marker_mm} mm) must be smaller than the square "
                              f"({self.square_mm} mm)")
        known = dictionary_names()
        if self.dictionary not in known:
            raise ConfigError(f"board: unknown ArUco dictionary {self.dictionary!r} (known: {', '.join(known)})")
        import cv2

        size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if size < self.markers:
            raise ConfigError(f"board: {self.cols}x{self.rows} squares need {self.markers} markers, dictionary "
                              f"{self.dictionary} has {size}")

    @classmethod
    def parse(cls, text: str) -> BoardSpec:
        """``charuco:COLSxROWS,SQUARE_MM,MARKER_MM,DICT``; a ConfigError names what is wrong."""
        m = _SPEC.match(text.strip().replace(" ", ""))
        if m is None:
            raise ConfigError(f"board {text!r}: expected charuco:COLSxROWS,SQUARE_MM,MARKER_MM,DICT, e.g. "
                              "charuco:9x7,30,22,DICT_4X4_50")
        cols, rows, square, marker, name = m.groups()
        name = name.upper()
        if not name.startswith("DICT_"):
            name = "DICT_" + name
        return cls(int(cols), int(rows), float(square), float(marker), name)

    def __str__(self) -> str:
        return f"charuco:{self.cols}x{self.rows},{self.square_mm:g},{self.marker_mm:g},{self.dictionary}"

    @property
    def markers(self) -> int:
        return (self.cols * self.rows) // 2

    @property
    def size_m(self) -> tuple[float, float]:
        """The board's extent along its x (columns) and y (rows), in m."""
        return 1e-3 * self.cols * self.square_mm, 1e-3 * self.rows * self.square_mm

    def cv_board(self):
        """The OpenCV ``CharucoBoard`` (lengths in m)."""
        import cv2

        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), 1e-3 * self.square_mm, 1e-3 * self.marker_mm,
                                      dictionary)

    def corners_m(self) -> np.ndarray:
        """The inner chessboard corners in the board frame (N×3, m), indexed by ChArUco corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    @property
    def center_m(self) -> np.ndarray:
        """The board's centre in its own frame."""
        w, h = self.size_m
        return np.array([w / 2, h / 2, 0.0])

    def image(self, px_per_square: int = 120) -> np.ndarray:
        """The board as printed, edge to edge (no margin), ``px_per_square`` pixels per square (gray uint8)."""
        img = self.cv_board().generateImage((self.cols * px_per_square, self.rows * px_per_square), marginSize=0,
                                            borderBits=1)
        return np.ascontiguousarray(img)
