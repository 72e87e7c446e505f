"""Occupancy grids: ROS map_server files (map.pgm + map.yaml) and rasterised layouts, and the wall
segments the physics world and the ray caster share.

The grid is stored with row 0 at the bottom (y grows with the row index), unlike the image, whose first
row is the top of the map.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from pnav.errors import PnavError

BoolGrid = npt.NDArray[np.bool_]
FloatArray = npt.NDArray[np.float64]

# A rectangle in world metres: (x_min_m, y_min_m, x_max_m, y_max_m).
Rect = tuple[float, float, float, float]


class MapError(PnavError):
    """A map file that cannot be used."""


@dataclass(frozen=True)
class OccupancyGrid:
    occupied: BoolGrid
    resolution_m: float
    origin_x_m: float
    origin_y_m: float

    @property
    def height_cells(self) -> int:
        return int(self.occupied.shape[0])

    @property
    def width_cells(self) -> int:
        return int(self.occupied.shape[1])

    @property
    def extent_m(self) -> Rect:
        return (
            self.origin_x_m,
            self.origin_y_m,
            self.origin_x_m + self.width_cells * self.resolution_m,
            self.origin_y_m + self.height_cells * self.resolution_m,
        )

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(row, column) of the cell containing a world point (may be outside the grid)."""
        column = math.floor((x_m - self.origin_x_m) / self.resolution_m)
        row = math.floor((y_m - self.origin_y_m) / self.resolution_m)
        return row, column

    def is_free(self, x_m: float, y_m: float) -> bool:
        row, column = self.cell_of(x_m, y_m)
        if not (0 <= row < self.height_cells and 0 <= column < self.width_cells):
            return False
        return not bool(self.occupied[row, column])

    def clearance_m(self) -> FloatArray:
        """Per cell, the distance from its centre to the nearest occupied cell's centre (inf if none)."""
        from scipy.ndimage import distance_transform_edt  # type: ignore[import-untyped]

        if not self.occupied.any():
            return np.full(self.occupied.shape, np.inf)
        return np.asarray(distance_transform_edt(~self.occupied), dtype=np.float64) * self.resolution_m


def _parse_map_yaml(path: Path) -> dict[str, str]:
    """The flat `key: value` subset of YAML that map_server writes."""
    values: dict[str, str] = {}
    for number, raw_line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise MapError(
                f"map {path}: line {number} is not `key: value`", "write map.yaml as map_server does"
            )
        values[key.strip()] = value.strip().strip("'\"")
    return values


def _yaml_float(values: dict[str, str], key: str, path: Path, default: float | None = None) -> float:
    if key not in values:
        if default is not None:
            return default
        raise MapError(f"map {path}: `{key}` is missing", f"add `{key}: ...` as map_server writes it")
    try:
        return float(values[key])
    except ValueError as error:
        raise MapError(f"map {path}: {key} = {values[key]!r} is not a number", "write a number") from error


def load_ros_map(yaml_path: str | Path) -> OccupancyGrid:
    """Loads a map_server map (trinary interpretation; unknown cells count as free space)."""
    from PIL import Image

    path = Path(yaml_path)
    if path.is_dir():
        path = path / "map.yaml"
    if not path.exists():
        raise MapError(f"map {path} not found", "give the path of a map.yaml (with its image beside it)")
    values = _parse_map_yaml(path)
    resolution_m = _yaml_float(values, "resolution", path)
    if resolution_m <= 0:
        raise MapError(f"map {path}: resolution = {resolution_m} is not positive", "use metres per cell > 0")
    origin_text = values.get("origin", "")
    try:
        origin = [float(item) for item in origin_text.strip("[]").split(",")]
    except ValueError as error:
        raise MapError(
            f"map {path}: origin = {origin_text!r} is not [x, y, yaw]", "write [x, y, yaw]"
        ) from error
    if len(origin) != 3:
        raise MapError(f"map {path}: origin = {origin_text!r} is not [x, y, yaw]", "write [x, y, yaw]")
    if origin[2] != 0.0:
        raise MapError(f"map {path}: a rotated origin (yaw {origin[2]}) is not supported", "use yaw 0")
    occupied_thresh = _yaml_float(values, "occupied_thresh", path, 0.65)
    negate = values.get("negate", "0") not in ("0", "false", "False")
    image_path = path.parent / values.get("image", "")
    if not values.get("image") or not image_path.exists():
        raise MapError(f"map {path}: image {image_path} not found", "put the .pgm beside the .yaml")
    with Image.open(image_path) as image:
        pixels = np.asarray(image.convert("L"), dtype=np.float64)
    occupancy = pixels / 255.0 if negate else (255.0 - pixels) / 255.0
    occupied = np.flipud(occupancy > occupied_thresh).copy()
    return OccupancyGrid(occupied, resolution_m, origin[0], origin[1])


def rasterise(rects: Sequence[Rect], extent: Rect, resolution_m: float) -> OccupancyGrid:
    """An occupancy grid of axis-aligned rectangles (a cell is occupied if its centre lies inside one)."""
    x0, y0, x1, y1 = extent
    width = math.ceil((x1 - x0) / resolution_m - 1e-9)
    height = math.ceil((y1 - y0) / resolution_m - 1e-9)
    xs = x0 + (np.arange(width) + 0.5) * resolution_m
    ys = y0 + (np.arange(height) + 0.5) * resolution_m
    occupied = np.zeros((height, width), dtype=bool)
    for rx0, ry0, rx1, ry1 in rects:
        columns = (xs >= rx0) & (xs <= rx1)
        rows = (ys >= ry0) & (ys <= ry1)
        occupied[np.ix_(rows, columns)] = True
    return OccupancyGrid(occupied, resolution_m, x0, y0)


def grid_rectangles(grid: OccupancyGrid) -> list[Rect]:
    """Occupied cells merged into rectangles: runs along each row, stacked while the next row repeats them."""
    runs_by_row: list[list[tuple[int, int]]] = []
    for row in grid.occupied:
        padded = np.concatenate(([False], row, [False])).astype(np.int8)
        edges = np.flatnonzero(np.diff(padded))
        runs_by_row.append([(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)])
    open_runs: dict[tuple[int, int], int] = {}
    rects_cells: list[tuple[int, int, int, int]] = []
    for row_index, runs in enumerate([*runs_by_row, []]):
        current = set(runs)
        for run in list(open_runs):
            if run not in current:
                rects_cells.append((run[0], open_runs.pop(run), run[1], row_index))
        for run in runs:
            open_runs.setdefault(run, row_index)
    res = grid.resolution_m
    return [
        (
            grid.origin_x_m + c0 * res,
            grid.origin_y_m + r0 * res,
            grid.origin_x_m + c1 * res,
            grid.origin_y_m + r1 * res,
        )
        for c0, r0, c1, r1 in rects_cells
    ]


def wall_segments(rects: Sequence[Rect], simplify_m: float = 0.0) -> FloatArray:
    """The outline of the union of rectangles as segments (M, 4): x0, y0, x1, y1 in metres, oriented with
    the solid on the left of a -> b (exteriors counter-clockwise, holes clockwise).

    With simplify_m > 0 the outline is simplified (Douglas-Peucker) so that the staircases of a grid's
    diagonal walls become single segments: the ray caster's cost grows with the segment count.
    """
    from shapely.geometry import MultiPolygon, Polygon, box
    from shapely.geometry.polygon import orient
    from shapely.ops import unary_union

    if not rects:
        return np.zeros((0, 4))
    union = unary_union([box(*rect) for rect in rects])
    if simplify_m > 0:
        union = union.simplify(simplify_m, preserve_topology=True)
    polygons: list[Polygon] = list(union.geoms) if isinstance(union, MultiPolygon) else [union]
    segments: list[tuple[float, float, float, float]] = []
    for polygon in (orient(polygon, sign=1.0) for polygon in polygons):
        for ring in [polygon.exterior, *polygon.interiors]:
            coords = list(ring.coords)
            for (ax, ay), (bx, by) in itertools.pairwise(coords):
                if ax != bx or ay != by:
                    segments.append((ax, ay, bx, by))
    return np.asarray(segments, dtype=np.float64).reshape(-1, 4)
