"""Items, bin specifications and the named presets.

The grid is in integer cells; metres are ``cells * cell_m``. A carton's real size may be any
length (``Item.size``, exact fractions of a cell); ``Item.dims`` is that size rounded up, the
cells it occupies.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from fractions import Fraction
from numbers import Integral, Real
from pathlib import Path

MAX_CELLS = 1024  # a bin side; keeps the EMS slot-order keys within int64


def _as_cell_count(value, what: str) -> int:
    """An exact positive integer number of cells, or a ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{what} must be an integer number of cells, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{what} must be finite, got {value!r}")
    if not isinstance(value, Integral) and float(value) != int(value):
        raise ValueError(f"{what} must be an integer number of cells, got {value!r}")
    if int(value) <= 0:
        raise ValueError(f"{what} must be positive, got {value!r}")
    return int(value)


def _as_length(value, what: str) -> Fraction:
    """An exact positive finite length (a number or a decimal string), or a ValueError naming ``what``."""
    if isinstance(value, bool):
        raise ValueError(f"{what} must be a number, got {value!r}")
    try:
        v = value if isinstance(value, Fraction) else Fraction(str(value).strip())
    except (ValueError, ZeroDivisionError):
        raise ValueError(f"{what} must be a finite number, got {value!r}") from None
    if v <= 0:
        raise ValueError(f"{what} must be positive, got {value!r}")
    return v


@dataclass(frozen=True)
class Item:
    """A cuboid carton.

    Fields:
        id:      non-negative integer, unique within an episode.
        dims:    ``(l, w, h)`` in whole cells: the cells the carton occupies (its real size
                 rounded up); ``l`` along the bin's x when not rotated, ``h`` always vertical
                 (boxes are never tipped).
        mass_kg: the carton's known mass, or ``None`` (the physical world then draws one from
                 its density range).
        size:    the real ``(l, w, h)`` in cells as exact fractions, or ``None`` when the carton
                 is exactly ``dims`` (a whole number of cells on every side). Build real-sized
                 items with ``Item.of_size``.
    """

    id: int
    dims: tuple[int, int, int]
    mass_kg: float | None = None
    size: tuple[Fraction, Fraction, Fraction] | None = None

    def __post_init__(self):
        if isinstance(self.id, bool) or not isinstance(self.id, Integral) or self.id < 0:
            raise ValueError(f"item id must be a non-negative integer, got {self.id!r}")
        dims = _triple(self.dims, f"item {self.id}: dims")
        dims = tuple(_as_cell_count(d, f"item {self.id} dims[{i}] ({'lwh'[i]})") for i, d in enumerate(dims))
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "dims", dims)
        if self.mass_kg is not None:
            m = self.mass_kg
            if isinstance(m, bool) or not isinstance(m, Real) or not math.isfinite(m) or m <= 0:
                raise ValueError(f"item {self.id}: mass_kg must be a positive finite number, got {m!r}")
            object.__setattr__(self, "mass_kg", float(m))
        if self.size is not None:
            size = tuple(_as_length(s, f"item {self.id} size[{i}] ({'lwh'[i]})")
                         for i, s in enumerate(_triple(self.size, f"item {self.id}: size")))
            up = tuple(math.ceil(s) for s in size)
            if up[2] != dims[2] or any(not up[k] <= dims[k] <= up[k] + 1 for k in range(2)):
                raise ValueError(f"item {self.id}: dims {dims} are not the real size {tuple(map(str, size))} "
                                 f"rounded up to whole cells (l and w: with a gap of at most a cell)")
            object.__setattr__(self, "size", None if size == dims else size)

    @classmethod
    def of_size(cls, item_id: int, size_cells, mass_kg: float | None = None, gap_cells=0) -> "Item":
        """A carton of real size ``size_cells`` (l, w, h; numbers or decimal strings, in cells) whose
        cells (``dims``) leave at least ``gap_cells`` (< 1) beside it in l and w (``BinSpec.gap_cells``);
        a size of whole cells on every side is a whole-cell carton (its cells are its nominal size)."""
        size = tuple(_as_length(s, f"item {item_id} size[{i}] ({'lwh'[i]})")
                     for i, s in enumerate(_triple(size_cells, f"item {item_id}: size")))
        gap = Fraction(0) if all(s.denominator == 1 for s in size) else Fraction(gap_cells)
        return cls(item_id, (math.ceil(size[0] + gap), math.ceil(size[1] + gap), math.ceil(size[2])), mass_kg, size)

    @property
    def extent(self) -> tuple[Fraction, Fraction, Fraction]:
        """The real ``(l, w, h)`` in cells (exact)."""
        return self.size if self.size is not None else tuple(Fraction(d) for d in self.dims)

    @property
    def volume(self) -> int | float:
        """Real volume in cells^3 (an int for a whole-cell carton)."""
        if self.size is None:
            l, w, h = self.dims
            return l * w * h
        l, w, h = self.size
        return float(l * w * h)

    def footprint(self, rotated: bool) -> tuple[int, int]:
        """``(extent along x, extent along y)`` in whole cells for the given orientation."""
        l, w, _ = self.dims
        return (w, l) if rotated else (l, w)

    def to_dict(self) -> dict:
        """``{"id", "dims"}`` plus the exact real size (fraction strings, cells) and the mass when set."""
        d = {"id": self.id, "dims": list(self.dims)}
        if self.size is not None:
            d["size_cells"] = [str(v) for v in self.size]
        if self.mass_kg is not None:
            d["mass_kg"] = self.mass_kg
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Item":
        """The item ``to_dict`` wrote."""
        size = d.get("size_cells")
        return cls(d["id"], tuple(d["dims"]), d.get("mass_kg"), tuple(size) if size is not None else None)


def _triple(value, what: str) -> tuple:
    try:
        t = tuple(value)
    except TypeError:
        raise ValueError(f"{what} must be a triple (l, w, h), got {value!r}") from None
    if len(t) != 3:
        raise ValueError(f"{what} must be a triple (l, w, h), got {value!r}")
    return t


@dataclass(frozen=True)
class BinSpec:
    """The container and the stability settings that go with it.

    Fields:
        name:             preset name (free text for user-made specs).
        size_cells:       ``(L, W, H)`` inner size in cells.
        cell_m:           metres per cell.
        delta_cog:        CoG uncertainty ratio (paper Eq. 1): the CoG may shift by up to
                          ``delta_cog * side`` along each horizontal axis.
        staging_capacity: number of staging slots outside the bin.
        buffer_cells:     clearance by which packed items are virtually enlarged (real-robot
                          extension; 0 = off).
        shrink_cells:     offset of the shrunk-window contact-consistency check (0 = off).
        margin_cells:     CoG box grown by this many cells on each side (safety margin).
        item_sides:       the preset's side lengths in cells (for generators), or ``None``.
        heights:          allowed heights in cells, or ``None`` = same as ``item_sides``.
        item_types:       explicit list of (l, w, h) types (overrides sides), or ``None``.
        item_range_mm:    ``(lo, hi)``: generated cartons have real sides drawn uniformly from
                          whole millimetres in ``[lo, hi]`` (overrides sides and types), or ``None``.
        item_skus:        with ``item_range_mm``: each generated sequence first draws this many
                          carton sizes (SKUs) and then its cartons uniformly from them; ``None``:
                          every carton has its own size.
        carton_gap_mm:    a real-sized carton's cells leave at least this much (mm, less than a
                          cell) beside its l and w (``Item.of_size``), so that cartons placed in
                          neighbouring windows never touch (a side of whole cells gets a cell more).
        item_orders:      with ``item_range_mm``: generated sequences are case-pick orders
                          (``tamp.packing.sequences.generate_order``: SKU sizes log-uniform in the
                          range, masses, the cases of one SKU arriving in a run); overrides
                          ``item_skus``.
    """

    name: str
    size_cells: tuple[int, int, int]
    cell_m: float
    delta_cog: float = 0.1
    staging_capacity: int = 6
    buffer_cells: int = 0
    shrink_cells: int = 0
    margin_cells: float = 0.0
    item_sides: tuple[int, ...] | None = None
    heights: tuple[int, ...] | None = None
    item_types: tuple[tuple[int, int, int], ...] | None = field(default=None)
    item_range_mm: tuple[int, int] | None = None
    item_skus: int | None = None
    item_orders: bool = False
    carton_gap_mm: float = 0.0

    def __post_init__(self):
        size = tuple(self.size_cells)
        if len(size) != 3:
            raise ValueError(f"bin {self.name!r}: size_cells must be (L, W, H), got {self.size_cells!r}")
        size = tuple(_as_cell_count(s, f"bin {self.name!r} size_cells[{i}]") for i, s in enumerate(size))
        if max(size) > MAX_CELLS:
            raise ValueError(f"bin {self.name!r}: every side must be <= {MAX_CELLS} cells, got {size}")
        object.__setattr__(self, "size_cells", size)
        if not (isinstance(self.cell_m, Real) and math.isfinite(self.cell_m) and self.cell_m > 0):
            raise ValueError(f"bin {self.name!r}: cell_m must be a positive finite length, got {self.cell_m!r}")
        if not (isinstance(self.delta_cog, Real) and 0 <= self.delta_cog < 0.5):
            raise ValueError(f"bin {self.name!r}: delta_cog must be in [0, 0.5), got {self.delta_cog!r}")
        if not (isinstance(self.margin_cells, Real) and math.isfinite(self.margin_cells) and self.margin_cells >= 0):
            raise ValueError(f"bin {self.name!r}: margin_cells must be >= 0, got {self.margin_cells!r}")
        for what in ("staging_capacity", "buffer_cells", "shrink_cells"):
            v = getattr(self, what)
            if isinstance(v, bool) or not isinstance(v, Integral) or v < 0:
                raise ValueError(f"bin {self.name!r}: {what} must be a non-negative integer, got {v!r}")
        if self.item_range_mm is not None:
            r = tuple(self.item_range_mm)
            if (len(r) != 2 or any(isinstance(v, bool) or not isinstance(v, Integral) for v in r)
                    or not 0 < r[0] <= r[1]):
                raise ValueError(f"bin {self.name!r}: item_range_mm must be whole millimetres 0 < lo <= hi, got {r!r}")
            if r[1] / 1000 > min(size[:2]) * self.cell_m or r[1] / 1000 > size[2] * self.cell_m:
                raise ValueError(f"bin {self.name!r}: item_range_mm {r} holds cartons larger than the bin")
            object.__setattr__(self, "item_range_mm", (int(r[0]), int(r[1])))
        if self.item_skus is not None and (isinstance(self.item_skus, bool) or not isinstance(self.item_skus, Integral)
                                           or self.item_skus < 1 or self.item_range_mm is None):
            raise ValueError(f"bin {self.name!r}: item_skus must be a positive integer with item_range_mm, "
                             f"got {self.item_skus!r}")
        gap = self.carton_gap_mm
        if isinstance(gap, bool) or not isinstance(gap, Real) or not (0 <= gap < 1000 * self.cell_m):
            raise ValueError(f"bin {self.name!r}: carton_gap_mm must be >= 0 and less than a cell, got {gap!r}")
        if not isinstance(self.item_orders, bool) or (self.item_orders and self.item_range_mm is None):
            raise ValueError(f"bin {self.name!r}: item_orders must be true or false, and true only with "
                             f"item_range_mm, got {self.item_orders!r}")
        if self.shrink_cells and 2 * self.shrink_cells >= min(self.min_side(), 10**9):
            raise ValueError(f"bin {self.name!r}: shrink_cells={self.shrink_cells} leaves no window for the smallest item")

    def min_side(self) -> int:
        if self.item_range_mm:
            return math.floor(Fraction(self.item_range_mm[0], 1000) / self.cell_fraction())
        if self.item_types:
            return min(min(t[:2]) for t in self.item_types)
        if self.item_sides:
            return min(self.item_sides)
        return 10**9

    @property
    def volume(self) -> int:
        L, W, H = self.size_cells
        return L * W * H

    @property
    def size_m(self) -> tuple[float, float, float]:
        """Inner ``(L, W, H)`` in metres."""
        return tuple(n * self.cell_m for n in self.size_cells)

    def cell_fraction(self) -> Fraction:
        """``cell_m`` as an exact fraction of a metre (unit conversions stay exact)."""
        return Fraction(str(self.cell_m))

    def gap_cells(self) -> Fraction:
        """``carton_gap_mm`` in cells, exact."""
        return Fraction(str(self.carton_gap_mm)) / (self.cell_fraction() * 1000)

    def delta_fraction(self) -> Fraction:
        """``delta_cog`` as an exact fraction (for integer-arithmetic validation)."""
        return Fraction(self.delta_cog).limit_denominator(1000)

    def margin_fraction(self) -> Fraction:
        return Fraction(self.margin_cells).limit_denominator(1000)

    def check_item(self, item: Item) -> Item:
        """Raise ValueError if ``item`` fits the bin in neither orientation."""
        L, W, H = self.size_cells
        l, w, h = item.dims
        b = self.buffer_cells
        if h > H:
            raise ValueError(f"item {item.id}: height {h} exceeds the bin height {H} cells")
        if not ((l + b <= L and w + b <= W) or (w + b <= L and l + b <= W)):
            raise ValueError(
                f"item {item.id}: footprint {l}x{w} (+{b} buffer) fits the {L}x{W} bin in no orientation")
        return item

    def with_cell(self, cell_m: float) -> "BinSpec":
        """The same physical bin and item set on a grid of ``cell_m`` (must divide all sizes)."""
        ratio = Fraction(self.cell_m).limit_denominator(10**6) / Fraction(cell_m).limit_denominator(10**6)

        def scale(n: int) -> int:
            v = n * ratio
            if v.denominator != 1:
                raise ValueError(f"bin {self.name!r}: {n} cells of {self.cell_m} m is no whole number of {cell_m} m cells")
            return int(v)

        return BinSpec(
            name=self.name, size_cells=tuple(scale(s) for s in self.size_cells), cell_m=cell_m,
            delta_cog=self.delta_cog, staging_capacity=self.staging_capacity,
            buffer_cells=scale(self.buffer_cells) if self.buffer_cells else 0,
            shrink_cells=scale(self.shrink_cells) if self.shrink_cells else 0,
            margin_cells=float(Fraction(self.margin_cells).limit_denominator(1000) * ratio),
            item_sides=tuple(scale(s) for s in self.item_sides) if self.item_sides else None,
            heights=tuple(scale(s) for s in self.heights) if self.heights else None,
            item_types=tuple(tuple(scale(d) for d in t) for t in self.item_types) if self.item_types else None,
            item_range_mm=self.item_range_mm, item_skus=self.item_skus, item_orders=self.item_orders,
            carton_gap_mm=self.carton_gap_mm,
        )

    def to_dict(self) -> dict:
        """The spec in cells and metres; ``from_dict`` rebuilds an equal spec."""
        return {
            "name": self.name, "size_cells": list(self.size_cells), "cell_m": self.cell_m,
            "delta_cog": self.delta_cog, "staging_capacity": self.staging_capacity,
            "buffer_cells": self.buffer_cells, "shrink_cells": self.shrink_cells,
            "margin_cells": self.margin_cells,
            "item_sides": list(self.item_sides) if self.item_sides else None,
            "heights": list(self.heights) if self.heights else None,
            "item_types": [list(t) for t in self.item_types] if self.item_types else None,
            "item_range_mm": list(self.item_range_mm) if self.item_range_mm else None,
            "item_skus": self.item_skus, "item_orders": self.item_orders, "carton_gap_mm": self.carton_gap_mm,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "BinSpec":
        """A spec from ``to_dict``'s form, or from millimetres: ``size_mm`` (L, W, H) and
        ``cell_mm`` instead of ``size_cells`` and ``cell_m``, and ``buffer_mm`` / ``shrink_mm`` /
        ``margin_mm`` instead of the ``*_cells`` fields (each a whole number of cells)."""
        if not isinstance(d, dict):
            raise ValueError(f"bin spec must be a mapping, got {d!r}")
        known = set(cls.__dataclass_fields__) | {"size_mm", "cell_mm", "buffer_mm", "shrink_mm", "margin_mm"}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"bin spec {d.get('name')!r}: unknown field(s) {', '.join(unknown)}")
        name = d.get("name")
        if not isinstance(name, str) or not name:
            raise ValueError(f"bin spec: 'name' must be a non-empty string, got {name!r}")
        try:
            fields = dict(d)
            if "size_mm" in d or "cell_mm" in d:
                for a, b in (("size_mm", "size_cells"), ("cell_mm", "cell_m")):
                    if a not in d:
                        raise ValueError(f"bin spec {name!r}: '{a}' is missing (size_mm and cell_mm go together)")
                    if b in d:
                        raise ValueError(f"bin spec {name!r}: give '{a}' or '{b}', not both")
                cell_mm = _as_length(d["cell_mm"], f"bin {name!r} cell_mm")
                fields["cell_m"] = float(cell_mm / 1000)
                fields["size_cells"] = [_whole_cells(v, cell_mm, f"bin {name!r} size_mm[{i}]")
                                        for i, v in enumerate(_triple(d["size_mm"], f"bin {name!r}: size_mm"))]
                for what in ("buffer", "shrink", "margin"):
                    if f"{what}_mm" in d:
                        if f"{what}_cells" in d:
                            raise ValueError(f"bin spec {name!r}: give '{what}_mm' or '{what}_cells', not both")
                        v = d[f"{what}_mm"]
                        fields[f"{what}_cells"] = 0 if v == 0 else _whole_cells(v, cell_mm, f"bin {name!r} {what}_mm")
            else:
                for what in ("size_cells", "cell_m"):
                    if what not in d:
                        raise ValueError(f"bin spec {name!r}: '{what}' (or size_mm and cell_mm) is missing")
            for k in ("size_mm", "cell_mm", "buffer_mm", "shrink_mm", "margin_mm"):
                fields.pop(k, None)
            for k in ("item_sides", "heights", "item_range_mm"):
                fields[k] = tuple(fields[k]) if fields.get(k) else None
            fields["item_types"] = tuple(tuple(t) for t in fields["item_types"]) if fields.get("item_types") else None
            fields["size_cells"] = tuple(fields["size_cells"])
            return cls(**fields)
        except TypeError as e:
            raise ValueError(f"bin spec {name!r} is malformed ({e})") from None

    @classmethod
    def from_file(cls, path) -> "BinSpec":
        """A spec from a YAML or JSON file holding ``from_dict``'s mapping."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"bin spec file {str(path)!r} does not exist")
        text = path.read_text()
        try:
            if path.suffix.lower() in (".yaml", ".yml"):
                import yaml  # only bin files need it

                d = yaml.safe_load(text)
            else:
                d = json.loads(text)
        except Exception as e:  # noqa: BLE001 - any parse error is a bad file, said with its name
            raise ValueError(f"bin spec file {path.name}: cannot parse ({e})") from None
        return cls.from_dict(d)

    def save(self, path) -> None:
        """Write ``to_dict`` as JSON (``from_file`` reads it back)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2))

    @property
    def has_item_set(self) -> bool:
        """The spec defines the cartons its sequences draw (``types`` lists them)."""
        return bool(self.item_range_mm or self.item_types or self.item_sides)

    def types(self) -> list[tuple[int, int, int]]:
        """All item types of the preset, in a fixed order; for ``item_range_mm``, every whole-cell
        size ``dims`` a generated carton can have (its sides rounded up)."""
        if self.item_range_mm:
            cell_mm = self.cell_fraction() * 1000
            lo, hi = (math.ceil(v / cell_mm) for v in self.item_range_mm)
            wide = math.ceil(self.item_range_mm[1] / cell_mm + self.gap_cells())  # l and w: with the gap
            sides = range(lo, wide + 1)
            return [(l, w, h) for l in sides for w in sides for h in range(lo, hi + 1)]
        if self.item_types:
            return [tuple(t) for t in self.item_types]
        if not self.item_sides:
            raise ValueError(f"bin {self.name!r} defines no item set")
        hs = self.heights or self.item_sides
        return [(l, w, h) for l in self.item_sides for w in self.item_sides for h in hs]


# The lab pallet's six carton sizes (mm). The founding paper names six sizes but not their values;
# it packs 16 of them at 71.2 % of its 550 x 450 x 450 mm pallet, 4.96 L a carton on average, so
# these are six common small shipping cartons (sides 100-300 mm) whose mean is 5.0 L.
LAB_CARTONS_MM = ((300, 200, 100), (250, 200, 100), (200, 150, 150), (250, 150, 120), (200, 200, 120), (180, 150, 200))
# the set the preset had before, twice the paper's mean volume (9.3 L): a bin file's item_types
LAB_LARGE_CARTONS_MM = ((300, 200, 150), (250, 200, 150), (200, 150, 100), (300, 250, 200), (350, 250, 150),
                        (200, 200, 200))

PRESETS: dict[str, BinSpec] = {
    "rs64": BinSpec("rs64", (60, 60, 60), 0.01, delta_cog=0.1, staging_capacity=6, item_sides=(12, 18, 24, 30)),
    "rs64-same-height": BinSpec("rs64-same-height", (60, 60, 60), 0.01, delta_cog=0.1, staging_capacity=6,
                                item_sides=(12, 18, 24, 30), heights=(12,)),
    "pct125": BinSpec("pct125", (10, 10, 10), 0.06, delta_cog=0.1, staging_capacity=6, item_sides=(1, 2, 3, 4, 5)),
    # the paper's buffer space and shrunk window (1 cell each) are left out: in the world they cost 0.16 of
    # utilisation and prevent nothing (20 episodes each way, docs/results/cell.md); the grounded eval's
    # --buffer-cells 1 --shrink-cells 1 (or a bin file's buffer_mm / shrink_mm) brings them back
    "lab": BinSpec("lab", (55, 45, 45), 0.01, delta_cog=0.1, staging_capacity=4,
                   item_types=tuple(tuple(d // 10 for d in c) for c in LAB_CARTONS_MM)),
    # a EUR pallet (1200 x 800 mm), stacked up to 1.2 m above the deck; case-pick orders of cases
    # with sides of 100-600 mm in whole mm, the cases of one SKU arriving in a run
    "pallet": BinSpec("pallet", (120, 80, 120), 0.01, delta_cog=0.1, staging_capacity=6,
                      item_range_mm=(100, 600), item_orders=True, carton_gap_mm=2.0),
}
DEFAULT_PRESET = "rs64"


def _whole_cells(value, cell_mm: Fraction, what: str) -> int:
    v = _as_length(value, what) / cell_mm
    if v.denominator != 1:
        raise ValueError(f"{what} = {value!r} is not a whole number of {cell_mm} mm cells")
    return int(v)


def preset(name: str) -> BinSpec:
    """The named preset, or a ValueError listing the known names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; known presets: {', '.join(PRESETS)}") from None


def spec_of(ref: "str | dict") -> BinSpec:
    """A preset by name, or a spec from its ``to_dict`` mapping (how jobs carry user bins)."""
    return BinSpec.from_dict(ref) if isinstance(ref, dict) else preset(ref)


def spec_from_args(args) -> BinSpec:
    """The bin of a command: the ``--bin FILE`` spec when given, else the ``--preset``."""
    path = getattr(args, "bin", None)
    return BinSpec.from_file(path) if path is not None else preset(getattr(args, "preset", DEFAULT_PRESET))
