"""The physical world: cartons released over an edge tip, stable stacks do not creep, picks
leave neighbours in place, the disturbed-subset settle agrees with an all-free one."""
import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from tamp.motion.cell import load_cell
from tamp.sim.world import Carton, PhysicalWorld, WorldConfig, pose_change, random_carton

# The 21-carton rs64 bin that `tamp pack --policy bestfit --seed 29 --length 80` packs:
# (l, w, h) in 10 mm cells, the bottom front-left corner (x, y, z) of its footprint in cells,
# and whether it is turned 90 deg.
FULL_STACK = [
    ((30, 24, 30), (0, 0, 0), False), ((12, 12, 30), (18, 12, 30), False), ((24, 18, 24), (0, 0, 30), True),
    ((24, 12, 12), (30, 0, 0), False), ((12, 30, 24), (30, 0, 12), True), ((24, 12, 18), (30, 0, 36), False),
    ((24, 24, 18), (30, 12, 0), False), ((18, 12, 12), (36, 24, 18), False), ((24, 18, 12), (30, 18, 30), False),
    ((12, 24, 12), (30, 24, 42), True), ((30, 24, 30), (0, 24, 0), False), ((12, 12, 18), (18, 0, 30), False),
    ((18, 24, 24), (0, 24, 30), False), ((18, 24, 18), (30, 36, 0), False), ((12, 18, 12), (18, 30, 30), False),
    ((18, 24, 12), (30, 36, 18), False), ((24, 18, 30), (30, 36, 30), True), ((12, 12, 18), (18, 36, 42), False),
    ((12, 12, 12), (18, 0, 48), False), ((12, 30, 30), (0, 48, 0), True), ((12, 24, 12), (0, 48, 30), True),
]

LIFT = WorldConfig().release_height_m


@pytest.fixture(scope="module")
def cell():
    return load_cell("rs64")


def in_bin(cell, x, y, z, size) -> RigidTransform:
    """Pose of a carton whose bottom front-left corner sits at bin-frame (x, y, z), axes as the bin's."""
    return cell.X_WBin @ RigidTransform(np.array([x, y, z]) + np.asarray(size) / 2)


def lifted(X: RigidTransform, dz: float = LIFT) -> RigidTransform:
    return RigidTransform(X.rotation(), X.translation() + [0.0, 0.0, dz])


def deliver(world, cell, carton, X_WC):
    """The cell's op: the carton arrives on the belt, is picked and released just above ``X_WC``."""
    world.add(carton, cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, carton.size_m[2] / 2]))
    world.pick(carton.id)
    return world.release(carton.id, lifted(X_WC))


def small_stack(cell):
    """A bridge on two columns with a box on the bridge, and a side neighbour: (Carton, X_WC) in order."""
    rng = np.random.default_rng(3)
    boxes = [((0.12, 0.12, 0.24), (0.0, 0.0, 0.0)), ((0.12, 0.12, 0.24), (0.18, 0.0, 0.0)),
             ((0.30, 0.12, 0.12), (0.0, 0.0, 0.24)), ((0.12, 0.12, 0.18), (0.09, 0.0, 0.36)),
             ((0.30, 0.18, 0.12), (0.0, 0.12, 0.0))]
    out = []
    for k, (size, corner) in enumerate(boxes):
        size = np.array(size)
        cog = np.array([*(rng.uniform(-0.1, 0.1, 2) * size[:2]), 0.0])
        out.append((Carton(k, size, float(rng.uniform(100, 500) * size.prod()), cog), in_bin(cell, *corner, size)))
    return out


def test_carton_released_over_an_edge_tips(cell):
    world = PhysicalWorld(cell)
    world.add(Carton(1, [0.3, 0.3, 0.12], 5.0), in_bin(cell, 0.0, 0.15, 0.0, [0.3, 0.3, 0.12]))
    # its centre (and CoG) 5 mm beyond the lower carton's edge at x = 0.3 m
    r = deliver(world, cell, Carton(2, [0.3, 0.3, 0.12], 5.0), in_bin(cell, 0.155, 0.15, 0.12, [0.3, 0.3, 0.12]))
    assert world.collapsed() == {2}
    assert pose_change(lifted(in_bin(cell, 0.155, 0.15, 0.12, [0.3, 0.3, 0.12])), r.X_WC_released)[1] > 20.0
    assert r.max_displacement_mm < 1.0  # the support stays


def test_a_carton_let_go_higher_falls_flat_and_has_not_collapsed(cell):
    """A carton released 12 mm above its support (more than the 10 mm a collapse moves) lands flat:
    that fall is its drop, not a collapse."""
    world = PhysicalWorld(cell)
    world.add(Carton(1, [0.3, 0.3, 0.12], 5.0), in_bin(cell, 0.0, 0.15, 0.0, [0.3, 0.3, 0.12]))
    X_WC = in_bin(cell, 0.0, 0.15, 0.12, [0.3, 0.3, 0.12])
    world.add(Carton(2, [0.3, 0.3, 0.12], 5.0), cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, 0.06]))
    world.pick(2)
    r = world.release(2, lifted(X_WC, 0.012))
    assert world.collapsed() == set()
    assert pose_change(X_WC, r.X_WC_released)[0] < 1e-3


def test_carton_released_just_inside_an_edge_stands(cell):
    world = PhysicalWorld(cell)
    world.add(Carton(1, [0.3, 0.3, 0.12], 5.0), in_bin(cell, 0.0, 0.15, 0.0, [0.3, 0.3, 0.12]))
    deliver(world, cell, Carton(2, [0.3, 0.3, 0.12], 5.0), in_bin(cell, 0.145, 0.15, 0.12, [0.3, 0.3, 0.12]))
    assert world.collapsed() == set()


def test_carton_yawed_overhanging_one_edge_with_flush_sides_stands(cell):
    # a carton turned -90 deg overhangs its support's -x edge by 60 mm, CoG 118 mm inside that
    # edge; its +-y sides flush with the support's (y = 0.48) or 0.4 mm beyond its -y side
    for y in (0.48, 0.4796):
        world = PhysicalWorld(cell)
        world.add(Carton(10, [0.238, 0.238, 0.18], 2.06, [-0.0165, 0.0052, 0.0]),
                  cell.X_WBin @ RigidTransform([0.48, 0.48, 0.09]))
        X_WC = cell.X_WBin @ RigidTransform(RotationMatrix.MakeZRotation(-np.pi / 2), [0.4502, y, 0.3003])
        r = deliver(world, cell, Carton(15, [0.238, 0.298, 0.24], 5.63, [0.0192, 0.0295, 0.0]), X_WC)
        assert world.collapsed() == set(), y
        assert pose_change(X_WC, r.X_WC_released)[0] < 1e-3, y


def test_single_support_stands_iff_its_cog_is_over_the_support(cell):
    """Random cartons on one support, overhanging one or two of its edges (a side on the other
    axis flush with the support's half the time), yaw 0 / 90 / 180 / 270 deg, dropped
    3.3 or 4.4 mm: a CoG 3 mm or more inside the support rectangle stands, 3 mm or more outside falls."""
    rng = np.random.default_rng(7)
    base = np.array([0.3, 0.3])  # bin-frame centre of the support
    for case in range(10):
        lower = np.array([*rng.uniform(0.18, 0.32, 2), rng.uniform(0.1, 0.2)])
        upper = np.array([*rng.uniform(0.18, 0.32, 2), rng.uniform(0.1, 0.24)])
        cog = np.array([*(rng.uniform(-0.1, 0.1, 2) * upper[:2]), 0.0])
        yaw = int(rng.integers(4)) * 90
        R = RotationMatrix.MakeZRotation(np.radians(yaw))
        half = np.abs(R.matrix()[:2, :2]) @ upper[:2] / 2  # world half extents
        cog_w = (R.matrix() @ cog)[:2]
        stands = case % 2 == 0
        overhung = [0, 1] if case % 4 >= 2 else [int(rng.integers(2))]
        margins = rng.uniform(0.003, 0.03, len(overhung))  # CoG inside each overhung edge (m)
        if not stands:
            margins[rng.integers(len(overhung))] *= -1
        centre = np.zeros(2)
        for ax in range(2):
            if ax in overhung:
                s = rng.choice([-1.0, 1.0])  # which of the support's edges it overhangs
                centre[ax] = s * (lower[ax] / 2 - margins[overhung.index(ax)]) - cog_w[ax]
            else:  # within the support on this axis, half the time flush with one of its sides
                lower[ax] = max(lower[ax], 2 * half[ax])
                room = lower[ax] / 2 - half[ax]
                centre[ax] = rng.choice([-1.0, 1.0]) * (room if rng.random() < 0.5 else rng.uniform(0, room))
        world = PhysicalWorld(cell)
        world.add(Carton(1, lower, 3.0), cell.X_WBin @ RigidTransform([*base, lower[2] / 2]))
        X_WC = cell.X_WBin @ RigidTransform(R, [*(base + centre), lower[2] + upper[2] / 2])
        mass = float(rng.uniform(100, 500) * upper.prod())
        # let go where the last step before contact ends 10 um above it, so that the next step
        # lands deepest: a drop of 3.3 or 4.4 mm, 1.1 or 1.26 mm into the support at a 4 ms step
        steps = int(rng.integers(6, 8))
        drop = 9.81 * WorldConfig().time_step_s ** 2 * steps * (steps + 1) / 2 + 1e-5
        world.add(Carton(2, upper, mass, cog), cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, upper[2] / 2]))
        world.pick(2)
        world.release(2, lifted(X_WC, drop))
        inside = np.min(lower[:2] / 2 - np.abs(centre + cog_w))  # CoG's distance inside the support (m)
        assert abs(inside) >= 0.003 - 1e-9 and (inside > 0) == stands, (case, inside)
        assert world.collapsed() == (set() if stands else {2}), (case, yaw, lower, upper, centre, cog, inside)


def test_carton_released_well_supported_settles(cell):
    world = PhysicalWorld(cell)
    world.add(Carton(1, [0.3, 0.3, 0.12], 5.0), in_bin(cell, 0.0, 0.15, 0.0, [0.3, 0.3, 0.12]))
    X = in_bin(cell, 0.05, 0.15, 0.12, [0.3, 0.3, 0.12])  # centre 100 mm inside the edge
    r = deliver(world, cell, Carton(2, [0.3, 0.3, 0.12], 5.0), X)
    d, a = pose_change(X, r.X_WC_released)
    assert r.at_rest and d < 1e-3 and a < 0.5
    assert world.collapsed() == set()


def test_small_stable_stack_does_not_creep(cell):
    world = PhysicalWorld(cell)
    settled = {}
    for carton, X in small_stack(cell):
        r = deliver(world, cell, carton, X)
        assert r.at_rest
        settled[carton.id] = r.X_WC_released
    for i, X in settled.items():
        d, a = pose_change(X, world.pose(i))
        assert d < 1e-3 and a < 0.5, (i, d, a)
    assert world.collapsed() == set()


def test_full_stack_built_op_by_op_does_not_creep(cell):
    world, rng, settled = PhysicalWorld(cell), np.random.default_rng(0), {}
    planned = {}
    for k, (dims, corner, rotated) in enumerate(FULL_STACK):
        carton = random_carton(k, np.array(dims) * 0.01, rng)
        placed = carton.size_m[[1, 0, 2]] if rotated else carton.size_m
        R = RotationMatrix.MakeZRotation(np.pi / 2 if rotated else 0.0)
        planned[k] = cell.X_WBin @ RigidTransform(R, np.array(corner) * 0.01 + placed / 2)
        r = deliver(world, cell, carton, planned[k])
        assert r.at_rest
        settled[k] = r.X_WC_released
    for k, X in settled.items():
        assert pose_change(X, world.pose(k))[0] < 1e-4, k
        assert pose_change(planned[k], world.pose(k))[0] < 5e-4, k
    assert world.collapsed() == set()


def test_pick_leaves_neighbours_in_place(cell):
    world = PhysicalWorld(cell)
    stack = small_stack(cell)
    for carton, X in stack:
        deliver(world, cell, carton, X)
    before = world.poses()
    r = world.pick(3)  # the top carton, from under nothing
    assert 2 in r.free_ids and 3 not in world.poses()
    for i, X in world.poses().items():
        d, a = pose_change(before[i], X)
        assert d < 0.5e-3 and a < 0.2, (i, d, a)
    r = world.pick(4)  # the side neighbour of the columns
    assert {0, 1} <= set(r.free_ids) and r.max_displacement_mm < 0.5
    assert world.collapsed() == set()


def test_disturbed_subset_agrees_with_all_free(cell):
    world = PhysicalWorld(cell)
    for carton, X in small_stack(cell):
        world.add(carton, cell.X_WConveyorPick @ RigidTransform([0.0, 0.0, carton.size_m[2] / 2]))
        world.pick(carton.id)
        reference = world.copy(WorldConfig(subset="all"))
        r = world.release(carton.id, lifted(X))
        r_all = reference.release(carton.id, lifted(X))
        assert len(r_all.free_ids) >= len(r.free_ids)
        for i, X_all in reference.poses().items():
            d, a = pose_change(X_all, world.pose(i))
            assert d < 1e-3 and a < 0.5, (carton.id, i, d, a)


def test_lever_tips_when_loaded_on_its_free_end(cell):
    # the lever's own CoG lies over its support; the tower on its free end tips it
    world = PhysicalWorld(cell)
    world.add(Carton(0, [0.12, 0.12, 0.12], 1.0), in_bin(cell, 0.2, 0.2, 0.0, [0.12, 0.12, 0.12]))
    r = deliver(world, cell, Carton(1, [0.3, 0.12, 0.12], 1.0), in_bin(cell, 0.11, 0.2, 0.12, [0.3, 0.12, 0.12]))
    assert world.collapsed() == set() and r.at_rest
    deliver(world, cell, Carton(2, [0.12, 0.12, 0.3], 10.0), in_bin(cell, 0.29, 0.2, 0.24, [0.12, 0.12, 0.3]))
    assert {1, 2} <= world.collapsed()


def test_bad_input_is_refused(cell):
    with pytest.raises(ValueError, match="size_m"):
        Carton(1, [0.3, 0.0, 0.1], 1.0)
    with pytest.raises(ValueError, match="mass_kg.*-2"):
        Carton(1, [0.3, 0.2, 0.1], -2.0)
    with pytest.raises(ValueError, match="cog_m"):
        Carton(1, [0.3, 0.2, 0.1], 1.0, [0.2, 0.0, 0.0])
    with pytest.raises(ValueError, match="delta_cog.*0.6"):
        random_carton(1, [0.3, 0.2, 0.1], np.random.default_rng(0), delta_cog=0.6)
    world = PhysicalWorld(cell)
    with pytest.raises(ValueError, match="unknown carton id 7"):
        world.pose(7)
    with pytest.raises(ValueError, match="unknown carton id 7"):
        world.pick(7)
    with pytest.raises(ValueError, match="NaN"):
        world.add(Carton(1, [0.3, 0.2, 0.1], 1.0), RigidTransform([np.nan, 0.0, 0.0]))
    world.add(Carton(1, [0.3, 0.2, 0.1], 1.0), RigidTransform([1.0, 0.0, 0.05]))
    with pytest.raises(ValueError, match="already in the world"):
        world.add(Carton(1, [0.3, 0.2, 0.1], 1.0), RigidTransform([1.0, 0.0, 0.05]))
    with pytest.raises(ValueError, match="carton 1 is not carried"):
        world.release(1, RigidTransform([1.0, 0.0, 0.05]))
    world.pick(1)
    with pytest.raises(ValueError, match=r"cartons \[1\] are carried"):
        world.settle([1])
    with pytest.raises(ValueError, match="NaN"):
        world.release(1, RigidTransform([1.0, np.nan, 0.05]))
    with pytest.raises(ValueError, match="rest_speed_m_s.*-1"):
        WorldConfig(rest_speed_m_s=-1.0)
    with pytest.raises(ValueError, match="contact.*'box'"):
        WorldConfig(contact="box")
