"""Seeded item-sequence generators for each preset, and sequence files (JSON or CSV) with units.

Items are drawn uniformly with replacement from the preset's types, or, for a preset with
``item_range_mm``, each side uniformly from the whole millimetres of that range (real-sized
cartons; with ``item_skus``, a sequence's cartons are drawn from that many such sizes), or, with
``item_orders``, as case-pick orders (``generate_order``) one after another. The
fixed test set of a preset is ``test_sequences(spec, n)``: sequence ``i`` is generated from
seed ``TEST_SEED + i``.

Files hold one sequence or many, sizes in a stated unit (``mm``, ``m`` or ``cells``; a size
need not be a whole number of cells) and an optional known mass:

* JSON ``{"unit": "mm", "items": [{"id": 0, "dims": [335, 203, 208], "mass_kg": 6.3}, ...]}``
  or ``{"unit": "mm", "sequences": [[...], [...]]}``; without ``unit`` the sizes are cells.
* CSV with the unit in the column names, ``id,l_mm,w_mm,h_mm,mass_kg`` (``l_m``..., or
  ``id,l,w,h`` for cells), and an optional ``sequence`` column that splits the rows into
  sequences (in order of first appearance). ``id`` may be left out (the row order numbers them).
"""
from __future__ import annotations

import csv
import io
import json
from fractions import Fraction
from pathlib import Path

import numpy as np

from .spec import BinSpec, Item

TEST_SEED = 20_250_000
DEFAULT_LENGTH = 150
UNITS_M = {"mm": Fraction(1, 1000), "m": Fraction(1)}  # metres per unit; "cells" uses the bin's cell


ORDER_SKUS = (5, 60)                 # SKUs in one case-pick order
ORDER_QUANTITY = (1, 20)             # cases of one SKU in an order
CASE_DENSITY_KG_M3 = (60.0, 400.0)   # a case's mass over its volume
CASE_MASS_KG = (0.5, 15.0)
CASE_MAX_HEIGHT_OVER_WIDTH = 2.0     # a case stands no taller than twice its narrow side


def sku_catalogue(range_mm: tuple[int, int], n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 4) SKUs: ``l >= w`` and ``h`` in whole mm, each side log-uniform in ``range_mm`` (small
    cases are the common ones), ``h <= CASE_MAX_HEIGHT_OVER_WIDTH * w``, and the mass in kg
    (density uniform in ``CASE_DENSITY_KG_M3``, clipped to ``CASE_MASS_KG``, to 10 g)."""
    lo, hi = range_mm
    out = np.empty((n, 4))
    k = 0
    while k < n:
        sides = np.floor(np.exp(rng.uniform(np.log(lo), np.log(hi + 1), (n, 3)))).clip(lo, hi)
        l, w, h = np.maximum(sides[:, 0], sides[:, 1]), np.minimum(sides[:, 0], sides[:, 1]), sides[:, 2]
        ok = h <= CASE_MAX_HEIGHT_OVER_WIDTH * w
        take = min(int(ok.sum()), n - k)
        out[k:k + take, :3] = np.stack([l, w, h], axis=1)[ok][:take]
        k += take
    volume_m3 = out[:, :3].prod(axis=1) / 1e9
    out[:, 3] = np.round(np.clip(rng.uniform(*CASE_DENSITY_KG_M3, n) * volume_m3, *CASE_MASS_KG), 2)
    return out


def generate_order(spec: BinSpec, seed: int, first_id: int = 0, index: int = 0) -> list[Item]:
    """Order ``index`` of ``seed``: ``ORDER_SKUS`` SKUs from ``sku_catalogue`` (sides in the spec's
    ``item_range_mm``), each ordered ``ORDER_QUANTITY`` times, whose cases arrive one SKU after
    another (runs of identical cases), each with its mass."""
    if not spec.item_range_mm:
        raise ValueError(f"bin {spec.name!r}: orders need real carton sizes (item_range_mm)")
    rng = np.random.default_rng([seed, index, 17])
    skus = sku_catalogue(spec.item_range_mm, int(rng.integers(ORDER_SKUS[0], ORDER_SKUS[1] + 1)), rng)
    quantity = rng.integers(ORDER_QUANTITY[0], ORDER_QUANTITY[1] + 1, len(skus))
    cell_mm = spec.cell_fraction() * 1000
    items = []
    for (l, w, h, mass), q in zip(skus, quantity):
        for _ in range(int(q)):
            size = [Fraction(int(v)) / cell_mm for v in (l, w, h)]
            items.append(Item.of_size(first_id + len(items), size, float(mass), spec.gap_cells()))
    return items


def generate_sequence(spec: BinSpec, length: int, seed: int, first_id: int = 0) -> list[Item]:
    """``length`` items of ``spec``'s item set from ``seed`` (see the module docstring); with
    ``item_orders``, the cases of orders 0, 1, ... of ``seed`` in turn, cut at ``length``."""
    if length < 0:
        raise ValueError(f"sequence length must be >= 0, got {length}")
    if spec.item_orders:
        items, k = [], 0
        while len(items) < length:
            items += generate_order(spec, seed, first_id + len(items), index=k)
            k += 1
        return items[:length]
    rng = np.random.default_rng(seed)
    if spec.item_range_mm:
        lo, hi = spec.item_range_mm
        cell_mm = spec.cell_fraction() * 1000
        if spec.item_skus:
            skus = rng.integers(lo, hi + 1, size=(spec.item_skus, 3))
            sides = skus[rng.integers(spec.item_skus, size=length)]
        else:
            sides = rng.integers(lo, hi + 1, size=(length, 3))
        return [Item.of_size(first_id + i, [Fraction(int(v)) / cell_mm for v in row], gap_cells=spec.gap_cells())
                for i, row in enumerate(sides)]
    types = spec.types()
    return [Item(first_id + i, types[t]) for i, t in enumerate(rng.integers(len(types), size=length))]


def test_sequences(spec: BinSpec, n: int, length: int = DEFAULT_LENGTH) -> list[list[Item]]:
    """The documented fixed test set: ``n`` sequences of ``length`` items."""
    return [generate_sequence(spec, length, TEST_SEED + i) for i in range(n)]


# -- files ---------------------------------------------------------------------------------

def _cells_per_unit(unit: str, spec: BinSpec | None, where: str) -> Fraction:
    if unit == "cells":
        return Fraction(1)
    if unit not in UNITS_M:
        raise ValueError(f"{where}: unknown unit {unit!r}; use one of mm, m, cells")
    if spec is None:
        raise ValueError(f"{where}: sizes in {unit} need a bin (its cell size) to convert them")
    return UNITS_M[unit] / spec.cell_fraction()


def _item(row: dict, unit: str, spec: BinSpec | None, where: str, default_id: int) -> Item:
    """One carton from ``{"id"?, "dims": (l, w, h), "mass_kg"?}`` in ``unit``; errors name ``where``."""
    scale = _cells_per_unit(unit, spec, where)
    try:
        item_id = row.get("id")
        item_id = default_id if item_id in (None, "") else _integer(item_id, f"{where}: id")
        dims = row["dims"]
        if isinstance(dims, (str, bytes)) or len(dims) != 3:
            raise ValueError(f"{where}: dims must be (l, w, h), got {dims!r}")
        size = []
        for axis, v in zip("lwh", dims):
            try:
                f = Fraction(str(v).strip())
            except (ValueError, ZeroDivisionError):
                raise ValueError(f"{where}: {axis} = {v!r} is not a finite number") from None
            if f <= 0:
                raise ValueError(f"{where}: {axis} = {v!r} must be positive")
            size.append(f * scale)
        mass = row.get("mass_kg")
        if mass in (None, ""):
            mass = None
        else:
            try:
                mass = float(mass)
            except ValueError:
                raise ValueError(f"{where}: mass_kg = {mass!r} is not a number") from None
        item = Item.of_size(item_id, size, mass, spec.gap_cells() if spec is not None else 0)
        if spec is not None:
            spec.check_item(item)
    except (KeyError, TypeError) as e:
        raise ValueError(f"{where}: expected an item with dims (l, w, h) ({e!r})") from None
    except ValueError as e:
        raise ValueError(str(e) if str(e).startswith(where) else f"{where}: {e}") from None
    return item


def _integer(v, what: str) -> int:
    try:
        f = Fraction(str(v).strip())
    except (ValueError, ZeroDivisionError):
        raise ValueError(f"{what} {v!r} is not an integer") from None
    if f.denominator != 1:
        raise ValueError(f"{what} {v!r} is not an integer")
    return int(f)


def _read_json(path: Path, text: str, spec: BinSpec | None) -> list[list[Item]]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path.name}: not valid JSON ({e})") from None
    if not isinstance(data, dict) or ("items" in data) == ("sequences" in data):
        raise ValueError(f"{path.name}: expected {{\"unit\", \"items\": [...]}} "
                         f"or {{\"unit\", \"sequences\": [[...]]}}")
    unit = data.get("unit", "cells")
    seqs = [data["items"]] if "items" in data else data["sequences"]
    if not isinstance(seqs, list) or not all(isinstance(s, list) for s in seqs):
        raise ValueError(f"{path.name}: 'sequences' must be a list of item lists")
    out = []
    for s, rows in enumerate(seqs):
        tag = "" if "items" in data else f" sequence {s}"
        out.append([_item(r if isinstance(r, dict) else {"dims": None}, unit, spec,
                          f"{path.name}{tag} item {n}", n) for n, r in enumerate(rows)])
    return out


def _csv_unit(fields: list[str], path: Path) -> str:
    """The unit named by the size columns (``l,w,h`` = cells, ``l_mm,w_mm,h_mm``, ...)."""
    if all(c in fields for c in "lwh"):
        return "cells"
    for unit in ("mm", "m", "cells"):
        if all(f"{c}_{unit}" in fields for c in "lwh"):
            return unit
    raise ValueError(f"{path.name} row 1: size columns must be l,w,h (cells) or l_mm,w_mm,h_mm "
                     f"(or _m, _cells: the unit in every name), got {','.join(fields)}")


def _read_csv(path: Path, text: str, spec: BinSpec | None) -> list[list[Item]]:
    reader = csv.DictReader(io.StringIO(text))
    fields = [f.strip() for f in (reader.fieldnames or [])]
    reader.fieldnames = fields
    unit = _csv_unit(fields, path)
    cols = ("l", "w", "h") if unit == "cells" and "l" in fields else tuple(f"{c}_{unit}" for c in "lwh")
    seqs: dict[str, list[Item]] = {}
    for n, r in enumerate(reader):
        where = f"{path.name} row {n + 2}"
        if None in r or any(r.get(c) is None for c in cols):
            raise ValueError(f"{where}: expected a value in each of the columns {','.join(fields)}")
        key = (r.get("sequence") or "").strip() if "sequence" in fields else ""
        seq = seqs.setdefault(key, [])
        seq.append(_item({"id": r.get("id"), "dims": [r[c] for c in cols], "mass_kg": r.get("mass_kg")},
                         unit, spec, where, len(seq)))
    return list(seqs.values()) if seqs else [[]]


def read_sequences(path, spec: BinSpec | None = None) -> list[list[Item]]:
    """Every sequence of a JSON or CSV file (see the module docstring), as cells of ``spec``'s
    grid; each carton is checked (and against ``spec``'s bin when given), errors name the row."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sequence file {str(path)!r} does not exist")
    text = path.read_text()
    seqs = _read_csv(path, text, spec) if path.suffix.lower() == ".csv" else _read_json(path, text, spec)
    for s, items in enumerate(seqs):
        if len({it.id for it in items}) != len(items):
            raise ValueError(f"{path.name}: item ids are not unique" + (f" in sequence {s}" if len(seqs) > 1 else ""))
    return seqs


def read_sequence(path, spec: BinSpec | None = None) -> list[Item]:
    """The one sequence of a file (``read_sequences`` for files holding several)."""
    seqs = read_sequences(path, spec)
    if len(seqs) != 1:
        raise ValueError(f"{Path(path).name} holds {len(seqs)} sequences, expected one")
    return seqs[0]


def _number(v: Fraction) -> str:
    """An exact decimal when the fraction has one, else a fraction string (both read back exactly)."""
    d = v.denominator
    for p in (2, 5):
        while d % p == 0:
            d //= p
    if d != 1:
        return str(v)
    digits = 0
    while (v * 10**digits).denominator != 1:
        digits += 1
    return f"{float(v):.{digits}f}" if digits else str(int(v))


def write_sequences(seqs: list[list[Item]], path, spec: BinSpec | None = None, unit: str = "cells") -> None:
    """Write sequences (one: an ``items`` file; several: ``sequences`` / a ``sequence`` column)
    with sizes in ``unit`` (``mm`` or ``m`` need ``spec``) and the masses that are known."""
    path = Path(path)
    per_cell = 1 / _cells_per_unit(unit, spec, path.name)
    sizes = [[[_number(v * per_cell) for v in it.extent] for it in items] for items in seqs]
    if path.suffix.lower() == ".csv":
        buf = io.StringIO()
        w = csv.writer(buf)
        suffix = "" if unit == "cells" else f"_{unit}"
        many = len(seqs) != 1
        w.writerow((["sequence"] if many else []) + ["id", f"l{suffix}", f"w{suffix}", f"h{suffix}", "mass_kg"])
        for s, items in enumerate(seqs):
            for it, size in zip(items, sizes[s]):
                w.writerow(([s] if many else []) + [it.id, *size, "" if it.mass_kg is None else it.mass_kg])
        path.write_text(buf.getvalue())
        return
    rows = [[{"id": it.id, "dims": [json.loads(v) if "/" not in v else v for v in size],
              **({} if it.mass_kg is None else {"mass_kg": it.mass_kg})}
             for it, size in zip(items, sizes[s])] for s, items in enumerate(seqs)]
    body = {"items": rows[0]} if len(seqs) == 1 else {"sequences": rows}
    path.write_text(json.dumps({"unit": unit, **body}))


def write_sequence(items: list[Item], path, spec: BinSpec | None = None, unit: str = "cells") -> None:
    """Write one sequence (see ``write_sequences``)."""
    write_sequences([items], path, spec, unit)


# -- evaluation jobs -----------------------------------------------------------------------

def job_fields(spec: BinSpec, items_file, user_bin: bool) -> tuple[int | None, dict, list[dict]]:
    """What an evaluation adds to its jobs for a user bin and/or a sequence file.

    Returns ``(n, config, per_job)``: the number of sequences in the file (None without one),
    the fields every job and the journal config get (empty for a preset and the test set, so
    such runs are unchanged), and per sequence of the file ``{"items": [...]}``.
    """
    config = {"bin": spec.to_dict()} if user_bin else {}
    if items_file is None:
        return None, config, []
    seqs = read_sequences(items_file, spec)
    config["items_file"] = str(items_file)
    return len(seqs), config, [{"items": [it.to_dict() for it in s]} for s in seqs]


def job_sequence(job: dict, spec: BinSpec) -> list[Item]:
    """The items of an evaluation job: its own (from a file), else with ``job["orders"]`` the whole
    test order ``job["index"]`` (``generate_order`` of seed ``TEST_SEED + index``), else test
    sequence ``job["index"]``."""
    if job.get("items") is not None:
        return [Item.from_dict(d) for d in job["items"]]
    if job.get("orders"):
        return generate_order(spec, TEST_SEED + job["index"])
    return generate_sequence(spec, job["length"], TEST_SEED + job["index"])


ORDER_FITS = 0.75  # an order whose cases' volume is at most this fraction of the bin is one that fits


def order_figures(rows: list[dict]) -> dict:
    """Per-order outcome of an evaluation over whole orders (rows with ``items_packed``,
    ``items_total`` and ``order_volume``, the cases' real volume over the bin's):
    ``orders_completed`` (every case packed) among the orders that fit ``ORDER_FITS`` of the
    bin, how many fit, and the fraction of all cases packed."""
    fit = [r for r in rows if r["order_volume"] <= ORDER_FITS]
    return {"orders": len(rows), "orders_fitting": len(fit),
            "orders_completed": (sum(r["items_packed"] == r["items_total"] for r in fit) / len(fit)) if fit else None,
            "cases_packed_fraction": sum(r["items_packed"] for r in rows) / max(1, sum(r["items_total"] for r in rows))}


def order_volume(items: list[Item], spec: BinSpec) -> float:
    """The cases' real volume as a fraction of the bin's."""
    return float(sum(it.volume for it in items)) / spec.volume
