"""The bin state: heightmap, feasibility map, placed items with their LBCPs, staging area.

``place()`` and ``remove()`` **mutate the state in place** (and return the placed record);
use ``copy()`` first where the old state must survive (search does).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache
from pathlib import Path

import numpy as np

from .lbcp import HEIGHT_Q, item_geometry, polygon_kernel, scale_for, validate_kernel
from .spec import BinSpec, Item

SCHEMA = "tamp.bin_state/1"


@dataclass(frozen=True)
class Placement:
    """Where an item goes: window origin ``(x, y)`` and bottom ``z`` in cells (the support
    height rounded up to a whole cell; ``PlacedItem.z_q`` is the exact one); ``rotated`` swaps
    the item's l and w (90 deg about z)."""

    item_id: int
    x: int
    y: int
    z: int
    rotated: bool


@dataclass(frozen=True)
class PlacedItem:
    """One packed box and its LBCP.

    Fields:
        item:      the item.
        placement: its placement (``z`` = support height).
        window:    ``(x, y, wx, wy)`` cells it occupies in the heightmap (footprint incl. buffer).
        lbcp:      (K, 2) int64 vertices (cells, bin frame, CCW) of its support polygon, which
                   is also the LBCP of its top face at height ``top``.
        top:       its real top rounded up to a whole cell (the heightmap over its window).
        z_q, top_q: real bottom and top in fine units (``HEIGHT_Q`` per cell).
        below_h, below_q, below_f, below_o: (wx, wy) heightmap / fine heightmap / feasibility /
                   owner patches under the window before it was placed (restored by ``remove``).
    """

    item: Item
    placement: Placement
    window: tuple[int, int, int, int]
    lbcp: np.ndarray
    top: int
    z_q: int
    top_q: int
    below_h: np.ndarray = field(repr=False)
    below_q: np.ndarray = field(repr=False)
    below_f: np.ndarray = field(repr=False)
    below_o: np.ndarray = field(repr=False)

    @property
    def dims_placed(self) -> tuple[Fraction, Fraction, Fraction]:
        """Real ``(extent x, extent y, h)`` in cells after rotation."""
        l, w, h = self.item.extent
        return (w, l, h) if self.placement.rotated else (l, w, h)


class BinState:
    """The symbolic world of one bin.

    Fields:
        spec:      the ``BinSpec``.
        heightmap: (L, W) int32, top surface height in cells, rounded up (0 = floor).
        height_q:  (L, W) int64, the real top surface height in units of 1/``HEIGHT_Q`` cell
                   (what stability is judged on).
        feasible:  (L, W) bool, the top surface at that cell lies on an LBCP (floor = P0).
        owner:     (L, W) int32, id of the item whose top face is the surface there (-1 = floor).
        items:     dict id -> ``PlacedItem``, in placement order.
        staging:   list of ``Item`` parked outside the bin (at most ``spec.staging_capacity``).
        cog_scale: ``D`` of ``lbcp.scale_for(spec)``: CoG-box coordinates are integers in 1/D cell.
    """

    def __init__(self, spec: BinSpec):
        L, W, _ = spec.size_cells
        self.spec = spec
        self.heightmap = np.zeros((L, W), np.int32)
        self.height_q = np.zeros((L, W), np.int64)
        self.feasible = np.ones((L, W), np.bool_)
        self.owner = np.full((L, W), -1, np.int32)
        self.items: dict[int, PlacedItem] = {}
        self.staging: list[Item] = []
        self.cog_scale = scale_for(spec)[0]
        self._geom = _geometry_cache(spec)

    # -- queries -------------------------------------------------------------------------
    def copy(self) -> "BinState":
        s = BinState.__new__(BinState)
        s.spec = self.spec
        s.heightmap = self.heightmap.copy()
        s.height_q = self.height_q.copy()
        s.feasible = self.feasible.copy()
        s.owner = self.owner.copy()
        s.items = dict(self.items)
        s.staging = list(self.staging)
        s.cog_scale, s._geom = self.cog_scale, self._geom
        return s

    @property
    def packed_volume(self) -> int | float:
        """Real volume of the packed cartons in cells^3."""
        return sum(p.item.volume for p in self.items.values())

    @property
    def utilization(self) -> float:
        return self.packed_volume / self.spec.volume

    def window_of(self, item: Item, x: int, y: int, rotated: bool) -> tuple[int, int, int, int]:
        fx, fy = item.footprint(rotated)
        b = self.spec.buffer_cells
        return int(x), int(y), fx + b, fy + b

    def geometry(self, item: Item) -> np.ndarray:
        """``item_geometry`` of ``item`` under this state's spec (cached per size)."""
        key = (item.dims, item.size)
        g = self._geom.get(key)
        if g is None:
            g = self._geom[key] = item_geometry(self.spec, item)
        return g

    def validate(self, item: Item, xs, ys, rotated) -> tuple[np.ndarray, np.ndarray]:
        """LBCP verdicts for placing ``item`` at windows ``(xs[a], ys[a])`` with ``rotated[a]``.

        Returns ``(mask, z)``: bool (n,) stable-and-fits, int (n,) support heights in cells
        (rounded up). Windows must lie inside the bin (the candidate generators guarantee it).
        """
        xs = np.ascontiguousarray(xs, np.int64)
        ys = np.ascontiguousarray(ys, np.int64)
        rot = np.ascontiguousarray(rotated, np.bool_)
        n = xs.shape[0]
        mask = np.empty(n, np.bool_)
        z = np.empty(n, np.int64)
        validate_kernel(self.height_q, self.feasible, xs, ys, rot, self.geometry(item),
                        self.spec.size_cells[2] * HEIGHT_Q, self.spec.shrink_cells, self.cog_scale, mask, z)
        return mask, z

    def is_stable(self, item: Item, x: int, y: int, rotated: bool) -> bool:
        self._check_window(item, x, y, rotated)
        mask, _ = self.validate(item, [x], [y], [rotated])
        return bool(mask[0])

    def supporters(self, item_id: int) -> set[int]:
        """Ids of the items directly under ``item_id`` (touching its bottom face)."""
        p = self.items[item_id]
        x, y, wx, wy = p.window
        ids = set()
        for other in self.items.values():
            if other.item.id == item_id or other.top_q != p.z_q:
                continue
            ox, oy, owx, owy = other.window
            if ox < x + wx and x < ox + owx and oy < y + wy and y < oy + owy:
                ids.add(other.item.id)
        return ids

    def blockers(self, item_id: int) -> set[int]:
        """Ids of the items above ``item_id``'s footprint (they must go before it can be lifted)."""
        p = self.items[item_id]
        x, y, wx, wy = p.window
        # every item over the footprint, not only the topmost ones the owner map shows
        ids = set()
        for other in self.items.values():
            ox, oy, owx, owy = other.window
            if (other.z_q >= p.top_q and other.item.id != item_id
                    and ox < x + wx and x < ox + owx and oy < y + wy and y < oy + owy):
                ids.add(other.item.id)
        return ids

    def is_unpackable(self, item_id: int) -> bool:
        """Directly unpackable: nothing rests on or hangs over it."""
        p = self.items[item_id]
        x, y, wx, wy = p.window
        return bool(np.all(self.owner[x:x + wx, y:y + wy] == item_id))

    def unpackable(self) -> list[int]:
        return [i for i in self.items if self.is_unpackable(i)]

    def set_heightmap(self, heightmap: np.ndarray) -> None:
        """Replace the surface by a whole-cell (L, W) heightmap, e.g. a perceived one; the fine
        heightmap follows it (feasibility, owners and items are kept)."""
        hm = np.asarray(heightmap)
        if hm.shape != self.heightmap.shape:
            raise ValueError(f"heightmap has shape {hm.shape}, the bin needs {self.heightmap.shape}")
        self.heightmap = np.ascontiguousarray(hm, np.int32)
        self.height_q = self.heightmap.astype(np.int64) * HEIGHT_Q

    # -- transitions ---------------------------------------------------------------------
    def place(self, item: Item, x: int, y: int, rotated: bool, *, check: bool = True) -> PlacedItem:
        """Put ``item`` with its window at ``(x, y)`` on the surface (in place; Alg. 2 update).

        With ``check`` (default) an unstable or out-of-bin placement raises ValueError.
        """
        if item.id in self.items:
            raise ValueError(f"item {item.id} is already in the bin")
        wx0, wy0, wx, wy = self._check_window(item, x, y, rotated)
        if check:
            mask, zs = self.validate(item, [x], [y], [rotated])
            if not mask[0]:
                raise ValueError(f"item {item.id} at (x={x}, y={y}, rotated={rotated}) is not LBCP-stable "
                                 f"or exceeds the bin height (support height {int(zs[0])})")
        g = self.geometry(item)[int(bool(rotated))]
        patch = np.empty((wx, wy), np.bool_)
        poly = polygon_kernel(self.height_q, self.feasible, x, y, wx, wy, int(g[2]), int(g[3]), patch)
        z_q = int(self.height_q[x:x + wx, y:y + wy].max())
        top_q = z_q + int(g[6])
        top = -(-top_q // HEIGHT_Q)
        rec = PlacedItem(item=item, placement=Placement(item.id, int(x), int(y), -(-z_q // HEIGHT_Q), bool(rotated)),
                         window=(int(x), int(y), wx, wy), lbcp=poly, top=top, z_q=z_q, top_q=top_q,
                         below_h=self.heightmap[x:x + wx, y:y + wy].copy(),
                         below_q=self.height_q[x:x + wx, y:y + wy].copy(),
                         below_f=self.feasible[x:x + wx, y:y + wy].copy(),
                         below_o=self.owner[x:x + wx, y:y + wy].copy())
        self.heightmap[x:x + wx, y:y + wy] = top
        self.height_q[x:x + wx, y:y + wy] = top_q
        self.feasible[x:x + wx, y:y + wy] = patch
        self.owner[x:x + wx, y:y + wy] = item.id
        self.items[item.id] = rec
        return rec

    def remove(self, item_id: int) -> PlacedItem:
        """Take a directly unpackable item out (in place); maps return to their exact earlier values."""
        if item_id not in self.items:
            raise ValueError(f"item {item_id} is not in the bin")
        if not self.is_unpackable(item_id):
            raise ValueError(f"item {item_id} is blocked by items {sorted(self.blockers(item_id))}")
        rec = self.items.pop(item_id)
        x, y, wx, wy = rec.window
        self.heightmap[x:x + wx, y:y + wy] = rec.below_h
        self.height_q[x:x + wx, y:y + wy] = rec.below_q
        self.feasible[x:x + wx, y:y + wy] = rec.below_f
        self.owner[x:x + wx, y:y + wy] = rec.below_o
        return rec

    def stage(self, item: Item) -> None:
        if len(self.staging) >= self.spec.staging_capacity:
            raise ValueError(f"staging area is full ({self.spec.staging_capacity} slots); cannot stage item {item.id}")
        self.staging.append(item)

    def unstage(self, item_id: int) -> Item:
        for k, it in enumerate(self.staging):
            if it.id == item_id:
                return self.staging.pop(k)
        raise ValueError(f"item {item_id} is not in the staging area")

    def _check_window(self, item: Item, x, y, rotated) -> tuple[int, int, int, int]:
        self.spec.check_item(item)
        x0, y0, wx, wy = self.window_of(item, x, y, rotated)
        L, W, _ = self.spec.size_cells
        if not (0 <= x0 and x0 + wx <= L and 0 <= y0 and y0 + wy <= W):
            raise ValueError(f"item {item.id}: window x={x} y={y} size {wx}x{wy} leaves the {L}x{W} bin")
        return x0, y0, wx, wy

    # -- serialisation -------------------------------------------------------------------
    def box_pose_m(self, rec: PlacedItem) -> tuple[list[float], list[float]]:
        """``(size_m, centre_m)`` of the real box in the bin frame (centred in its window)."""
        c = self.spec.cell_m
        fx, fy, h = rec.dims_placed
        x, y, wx, wy = rec.window
        size = [float(fx) * c, float(fy) * c, float(h) * c]
        centre = [(x + wx / 2) * c, (y + wy / 2) * c, (rec.z_q / HEIGHT_Q + float(h) / 2) * c]
        return size, centre

    def to_json(self) -> str:
        items = []
        for rec in self.items.values():
            size, centre = self.box_pose_m(rec)
            p = rec.placement
            items.append({
                **rec.item.to_dict(),
                "placement": {"x": p.x, "y": p.y, "z": p.z, "rotated": p.rotated},
                "lbcp": rec.lbcp.tolist(), "top": rec.top,
                "size_m": size, "center_m": centre, "yaw_deg": 90.0 if p.rotated else 0.0,
            })
        return json.dumps({
            "schema": SCHEMA, "spec": self.spec.to_dict(), "items": items,
            "staging": [it.to_dict() for it in self.staging],
            "heightmap": self.heightmap.tolist(), "feasible": self.feasible.astype(int).tolist(),
        })

    @classmethod
    def from_json(cls, text: str) -> "BinState":
        """Rebuild a state by replaying its placements in order; checks the maps match."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ValueError(f"bin state JSON is corrupted: {e}") from None
        if not isinstance(d, dict) or d.get("schema") != SCHEMA:
            raise ValueError(f"not a bin state (schema {d.get('schema') if isinstance(d, dict) else None!r}, "
                             f"expected {SCHEMA!r})")
        state = cls(BinSpec.from_dict(d.get("spec")))  # a missing spec is malformed, not a KeyError
        try:
            for it in d["items"]:
                p = it["placement"]
                state.place(Item.from_dict(it), p["x"], p["y"], p["rotated"], check=False)
                if state.items[it["id"]].placement.z != p["z"]:
                    raise ValueError(f"item {it['id']}: stored z={p['z']} disagrees with the replayed surface")
            for it in d["staging"]:
                state.staging.append(Item.from_dict(it))
        except (KeyError, TypeError) as e:
            raise ValueError(f"bin state JSON is malformed: {e!r}") from None
        if "heightmap" in d and not np.array_equal(state.heightmap, np.asarray(d["heightmap"])):
            raise ValueError("bin state JSON: stored heightmap disagrees with the replayed items")
        if "feasible" in d and not np.array_equal(state.feasible, np.asarray(d["feasible"], bool)):
            raise ValueError("bin state JSON: stored feasibility map disagrees with the replayed items")
        return state

    def save(self, path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path) -> "BinState":
        return cls.from_json(Path(path).read_text())


@lru_cache(maxsize=None)
def _geometry_cache(spec: BinSpec) -> dict:
    """One shared ``(dims, size) -> item_geometry`` table per spec."""
    return {}

