"""mission.py and the shipped missions: strict parsing (every error case) and the scenario geometry
(docs/algorithms.md §8)."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
import tomllib
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mavformation.config import (
    ControlConfig,
    FormationConfig,
    MotionConfig,
    PlannerConfig,
    VehiclesConfig,
    planner_inflation_m,
)
from mavformation.errors import MissionError
from mavformation.geometry import Circle, Polygon, obstacle_distance
from mavformation.mission import Mission, load_mission, parse_mission
from mavformation.random_maps import RandomMapSpec, feasible, generate_random_map
from mavformation.world import Bounds, World
from tests.support import MISSIONS

# ρ_infl of the §4.4 design in corridor mode: s⊥ floor (d_sep 1.5 m + the mission's pair margin over the
# 4 m lateral pairs) x h_lat 2 m + r_safe 0.80 m. The U-trap and the stair corridor keep the default 0.10 m
# margin (s⊥ floor 0.40); random_dense certifies 0.25 m (s⊥ floor 0.4375), the tracking error its pivots
# at the floor were measured to need
RHO_M = 1.60
RANDOM_DENSE_RHO_M = 1.675
SHIPPED_RHO_M = {"u_trap": RHO_M, "stair_corridor": RHO_M, "random_dense": RANDOM_DENSE_RHO_M}
SHIPPED = sorted(MISSIONS.glob("*.toml"))
PAPER = [p for p in SHIPPED if p.stem != "swarm_50"]  # the three §6 scenarios with the §4.3 design


def raw(name: str = "u_trap") -> dict[str, Any]:
    with (MISSIONS / f"{name}.toml").open("rb") as f:
        return tomllib.load(f)


@pytest.mark.parametrize("path", PAPER, ids=lambda p: p.name)
def test_every_shipped_mission_loads_with_the_paper_formation(path: Path) -> None:
    m = load_mission(path)
    assert isinstance(m, Mission) and m.source == str(path)
    f = m.formation
    nominal = [[4, 0], [2, 2], [2, -2], [0, 2], [0, -2], [-2, 2], [-2, -2]]
    np.testing.assert_array_equal(f.positions_m, nominal)
    assert f.leaders == (0, 1, 2) and len(f.edges) == 12
    assert (3, 4) in f.edges and (1, 6) in f.edges  # 4-5 and 2-7, converted to 0-based
    assert m.planner_inflation_m == pytest.approx(SHIPPED_RHO_M[path.stem])
    assert f.safety_radius_m == pytest.approx(0.80)
    assert m.vehicles.altitude_m == 10.0 and m.vehicles.home == (47.397742, 8.545594, 488.0)
    assert m.motion.cruise_speed_m_s == 1.5 and m.control.rate_hz == 20.0
    assert m.free_space().point_free_xy(*m.start_xy_m) and m.free_space().point_free_xy(*m.goal_xy_m)


def test_u_trap_geometry_matches_section_6_2() -> None:
    m = load_mission(MISSIONS / "u_trap.toml")
    assert m.planner.step_m == 2.0 and m.planner.max_iterations == 5000
    np.testing.assert_array_equal(m.start_xy_m, [8, 50])
    np.testing.assert_array_equal(m.goal_xy_m, [94, 50])
    w = m.world
    assert (w.bounds.xmin, w.bounds.xmax, w.bounds.ymin, w.bounds.ymax) == (0, 100, 0, 100)
    assert len(w.obstacles) == 12
    grid = np.linspace(0.05, 0.95, 10)
    for xb, yc in ((38, 50), (58, 32), (58, 68), (78, 50)):
        # sample the trap's box [x_b-8, x_b+2] x [y_c-7, y_c+7] off the internal lines
        xs = xb - 8 + 10 * grid
        ys = yc - 7 + 14 * grid
        pts = np.array([(x, y) for x in xs for y in ys])
        interior = (pts[:, 0] < xb) & (np.abs(pts[:, 1] - yc) < 5)
        solid = w.distance(pts) == 0.0
        np.testing.assert_array_equal(solid, ~interior)
        # the interior is 10 m wide and 8 m deep, open toward -x
        c = np.array([[xb - 4.0, yc]])
        up, down, back, out = (float(w.ray_distance(c, [d], 50.0)[0])
                               for d in ([0, 1], [0, -1], [1, 0], [-1, 0]))
        assert (up, down, back) == pytest.approx((5.0, 5.0, 4.0))
        assert out > 4.0
    # the gap between traps 2 and 3 around the start-goal line is y in [39, 61]
    assert float(w.ray_distance([[54.0, 50.0]], [[0.0, 1.0]], 50.0)[0]) == pytest.approx(11.0)


def test_stair_corridor_matches_section_6_3() -> None:
    m = load_mission(MISSIONS / "stair_corridor.toml")
    assert m.planner.step_m == 1.0 and m.planner.max_iterations == 20000
    w = m.world
    assert all(isinstance(o, Polygon) for o in w.obstacles) and len(w.obstacles) == 2
    # exact: the two pieces tile W minus the rooms
    free_area = 100.0 * 100.0 - sum(o.area_m2 for o in w.obstacles if isinstance(o, Polygon))
    assert free_area == pytest.approx(1501.0, abs=1e-9)
    # independent Monte Carlo estimate of the free area, and free = inside some room
    rng = np.random.default_rng(3)
    pts = rng.uniform(0.0, 100.0, (40_000, 2))
    corners = np.array([[5, 5], [19, 17.5], [31.5, 31.5], [45.5, 44], [58, 58], [72, 70.5]])
    in_room = np.zeros(len(pts), dtype=bool)
    for c in corners:
        in_room |= np.all((pts > c) & (pts < c + 16), axis=1)
    free = w.distance(pts) > 0.0
    np.testing.assert_array_equal(free, in_room)
    assert free.mean() * 1e4 == pytest.approx(1501.0, rel=0.06)
    # the five junctions: 4.03 m between two reflex corners; the pinch midpoint is 2.016 m from the walls
    for a, b in itertools.pairwise(corners):
        c1, c2 = np.array([b[0], a[1] + 16]), np.array([a[0] + 16, b[1]])
        width = float(np.hypot(*(c1 - c2)))
        assert width == pytest.approx(4.031, abs=1e-3)
        assert float(w.distance(((c1 + c2) / 2)[None])[0]) == pytest.approx(width / 2, abs=1e-9)
    fs = m.free_space()
    assert fs.point_free_xy(13.0, 13.0) and fs.point_free_xy(80.0, 78.5)
    assert fs.segment_free_xy(13.0, 13.0, 27.0, 25.5)  # centre to centre: through the junction, 1.97 m
    assert not fs.segment_free_xy(13.0, 13.0, 27.0, 20.0)  # cuts the wall below room 1


@pytest.fixture(scope="module")
def random_maps() -> list[Any]:
    spec = RandomMapSpec()
    b = Bounds(-10.0, 110.0, -10.0, 110.0)
    return [generate_random_map(spec, k, bounds=b, start_xy_m=np.zeros(2), goal_xy_m=np.full(2, 100.0),
                                rho_m=RANDOM_DENSE_RHO_M) for k in range(20)]


def test_random_maps_follow_section_6_4(random_maps: list[Any]) -> None:
    start, goal = np.zeros(2), np.full(2, 100.0)
    world_bounds = Bounds(-10.0, 110.0, -10.0, 110.0)
    kinds: set[str] = set()
    for k, rm in enumerate(random_maps):
        obs = rm.obstacles
        assert len(obs) == 18
        assert rm.seed == 1000 + k + 100 * rm.attempt
        for i, o in enumerate(obs):
            x0, y0, x1, y1 = o.bbox
            assert min(x0, y0) >= 0.0 and max(x1, y1) <= 100.0
            assert np.all(o.signed_distance(np.array([start, goal])) >= 12.0)
            for other in obs[:i]:
                ox0, oy0, ox1, oy1 = other.bbox
                box_gap = math.hypot(max(0.0, ox0 - x1, x0 - ox1), max(0.0, oy0 - y1, y0 - oy1))
                assert box_gap >= 4.0 or obstacle_distance(o, other) >= 4.0
            kinds.add("circle" if isinstance(o, Circle) else f"polygon{len(o.vertices_xy_m)}")
            if isinstance(o, Circle):
                assert 3.0 <= o.radius_m <= 8.0
        world = World(world_bounds, obs)
        assert feasible(world, start, goal, rho_m=RANDOM_DENSE_RHO_M, grid_m=0.5)
    assert {"circle", "polygon4"} <= kinds and any(k in kinds for k in ("polygon5", "polygon6", "polygon7"))


def same_obstacles(first: tuple[Any, ...], second: tuple[Any, ...]) -> None:
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        assert type(a) is type(b)
        if isinstance(a, Circle) and isinstance(b, Circle):
            assert a.radius_m == b.radius_m
            np.testing.assert_array_equal(a.center_xy_m, b.center_xy_m)
        elif isinstance(a, Polygon) and isinstance(b, Polygon):
            np.testing.assert_array_equal(a.vertices_xy_m, b.vertices_xy_m)


def test_random_maps_are_deterministic_and_selected_by_map_index(random_maps: list[Any]) -> None:
    spec, b = RandomMapSpec(), Bounds(-10.0, 110.0, -10.0, 110.0)
    for k, first in enumerate(random_maps):  # every map, generated a second time
        again = generate_random_map(spec, k, bounds=b, start_xy_m=np.zeros(2), goal_xy_m=np.full(2, 100.0),
                                    rho_m=RANDOM_DENSE_RHO_M)
        same_obstacles(first.obstacles, again.obstacles)
    m = load_mission(MISSIONS / "random_dense.toml")
    assert m.map_index == 0
    m3 = load_mission(MISSIONS / "random_dense.toml", map_index=3)
    assert m3.map_index == 3
    for mission, k in ((m, 0), (m3, 3)):
        same_obstacles(mission.world.obstacles, random_maps[k].obstacles)
    assert m.world.bounds == b
    # distinct seeds give distinct maps
    assert not np.array_equal(random_maps[0].obstacles[0].bbox, random_maps[1].obstacles[0].bbox)


def test_random_map_feasibility_by_independent_bfs(random_maps: list[Any]) -> None:
    rho, h = RANDOM_DENSE_RHO_M, 0.5
    for rm in random_maps[:1]:
        world = World(Bounds(-10.0, 110.0, -10.0, 110.0), rm.obstacles)
        n = 241
        axis = -10.0 + h * np.arange(n)
        gx, gy = np.meshgrid(axis, axis)
        pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
        inside = world.bounds.shrink(rho).contains(pts)
        free = (inside & (world.distance(pts) >= rho)).reshape(n, n)
        start, goal = (20, 20), (220, 220)  # (0, 0) and (100, 100) as (row, col)
        seen = {start}
        todo = deque([start])
        while todo:
            r, c = todo.popleft()
            for nb in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= nb[0] < n and 0 <= nb[1] < n and free[nb] and nb not in seen:
                    seen.add(nb)
                    todo.append(nb)
        assert goal in seen


# ---- every way a mission can be wrong --------------------------------------------------------------

def bad(data: dict[str, Any], key_path: str, map_index: int | None = None) -> MissionError:
    with pytest.raises(MissionError) as info:
        parse_mission(data, "test.toml", map_index)
    assert info.value.key_path == key_path, str(info.value)
    assert info.value.source == "test.toml" and str(info.value).startswith(f"test.toml: {key_path}")
    return info.value


def edit(path: str, value: Any, name: str = "u_trap") -> dict[str, Any]:
    data = copy.deepcopy(raw(name))
    node: Any = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node.setdefault(k, {})
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[int(keys[-1]) if keys[-1].isdigit() else keys[-1]] = value
    return data


DELETE = object()


@pytest.mark.parametrize(("path", "value", "key_path"), [
    ("colour", "red", "colour"),
    ("planner.stepsize", 2.0, "planner.stepsize"),
    ("world.obstacles.0.radius_m", 2.0, "world.obstacles[0].radius_m"),
    ("world.walls", [], "world.walls"),
    ("formation.positions_m", [[0, 0]], "formation.positions_m"),
    ("vehicles.home", [0, 0], "vehicles.home"),
])
def test_unknown_keys_at_every_level(path: str, value: Any, key_path: str) -> None:
    err = bad(edit(path, value), key_path)
    assert "unknown key" in err.problem


@pytest.mark.parametrize(("path", "value", "key_path"), [
    ("planner.step_m", "2.0", "planner.step_m"),
    ("planner.step_m", True, "planner.step_m"),
    ("planner.max_iterations", 2.5, "planner.max_iterations"),
    ("planner.max_iterations", True, "planner.max_iterations"),
    ("planner.prune", 1, "planner.prune"),
    ("planner.algorithm", 3, "planner.algorithm"),
    ("planner.algorithm", "a-star", "planner.algorithm"),
    ("name", 7, "name"),
    ("start", [1.0], "start"),
    ("start", "origin", "start"),
    ("goal", [90.0, "50"], "goal[1]"),
    ("world.bounds", [0, 100, 0], "world.bounds"),
    ("world.obstacles.0.kind", "blob", "world.obstacles[0].kind"),
    ("world.obstacles.0", "box", "world.obstacles[0]"),
    ("formation.leaders", [1.0, 2, 3], "formation.leaders[0]"),
    ("formation.edges", [[1, 2, 3]], "formation.edges[0]"),
    ("formation.edges", [[1, 1]], "formation.edges[0]"),
    ("formation", "seven", "formation"),
    ("vehicles.sysids", [1, 2], "vehicles.sysids"),
    ("vehicles.sysids", ["1"], "vehicles.sysids[0]"),
])
def test_wrong_types(path: str, value: Any, key_path: str) -> None:
    bad(edit(path, value), key_path)


def test_ints_are_accepted_for_floats() -> None:
    m = parse_mission(edit("planner.step_m", 2), "test.toml")
    assert m.planner.step_m == 2.0 and isinstance(m.planner.step_m, float)


@pytest.mark.parametrize(("path", "value", "key_path"), [
    ("planner.step_m", math.inf, "planner.step_m"),
    ("motion.cruise_speed_m_s", math.nan, "motion.cruise_speed_m_s"),
    ("start", [math.nan, 50.0], "start[0]"),
    ("world.obstacles.0.center", [math.inf, 0.0], "world.obstacles[0].center[0]"),
])
def test_non_finite_numbers(path: str, value: Any, key_path: str) -> None:
    err = bad(edit(path, value), key_path)
    assert "finite" in err.problem


def test_out_of_range_settings_name_their_key() -> None:
    assert "[0, 1]" in bad(edit("planner.goal_bias", 1.5), "planner.goal_bias").problem
    bad(edit("control.rate_hz", 0.0), "control.rate_hz")
    bad(edit("vehicles.home_lat_deg", 91.0), "vehicles.home_lat_deg")
    bad(edit("formation.leaders", [1, 9, 3]), "formation")  # agent 9 of 7


def test_bad_shapes() -> None:
    bowtie = {"kind": "polygon", "vertices": [[60, 10], [70, 20], [70, 10], [60, 15]]}
    data = raw()
    data["world"]["obstacles"].append(bowtie)
    err = bad(data, "world.obstacles[12]")
    assert "self-intersecting" in err.problem
    bad(edit("world.obstacles.0", {"kind": "circle", "center": [60, 10], "radius_m": -1.0}),
        "world.obstacles[0]")
    bad(edit("world.obstacles.0.size_m", [0.0, 2.0]), "world.obstacles[0]")
    bad(edit("world.bounds", [100, 0, 0, 100]), "world.bounds")


def test_start_and_goal_must_be_free() -> None:
    err = bad(edit("start", [38.5, 50.0]), "start")  # on trap 1's inflated back wall
    assert "inside obstacle" in err.problem
    err = bad(edit("start", [37.0, 50.0]), "start")  # 1 m from the wall: inside the 1.60 m inflation
    assert "inside obstacle" in err.problem
    err = bad(edit("goal", [99.0, 50.0]), "goal")  # outside [1.60, 98.40]^2
    assert "outside the workspace" in err.problem
    bad(edit("goal", [150.0, 50.0]), "goal")


def test_more_agents_than_system_ids_are_refused_before_any_stress_work() -> None:
    data = raw()
    data["formation"]["positions"] = [[2.0 * (k % 20), 2.0 * (k // 20)] for k in range(255)]
    del data["formation"]["leaders"], data["formation"]["edges"]
    err = bad(data, "formation.positions")
    assert "255 vehicles" in err.problem and "1..254" in err.problem


def test_swarm_50_generates_its_design() -> None:
    m = load_mission(MISSIONS / "swarm_50.toml")
    assert m.formation.count == 50 and m.formation.leaders == (0, 9, 40)
    assert m.graph is not None and min(m.graph.shape.degrees) >= 3 and max(m.graph.shape.degrees) <= 12
    assert len(m.formation.edges) < 3 * 50 - 6


def test_leaders_and_edges_left_out_are_chosen_and_generated() -> None:
    data = raw()
    del data["formation"]["leaders"], data["formation"]["edges"]
    m = parse_mission(data, "test.toml")
    f = m.formation
    assert f.leaders == (0, 5, 6)  # the widest triangle of the §4.3 shape: the nose and the two tails
    assert len(f.edges) >= 2 * f.count - 2 and min(m.formation_graph().shape.degrees) >= 3
    assert m.graph is m.formation_graph()  # computed once, when the file was read
    np.testing.assert_allclose(m.graph.gain @ f.positions_m[[0, 5, 6]], f.positions_m[1:5], atol=1e-9)


def test_schema_version() -> None:
    bad(edit("schema_version", 2), "schema_version")
    bad(edit("schema_version", "1"), "schema_version")
    bad(edit("schema_version", True), "schema_version")
    err = bad(edit("schema_version", DELETE), "schema_version")
    assert err.problem == "missing required key"


@pytest.mark.parametrize(("path", "key_path"), [
    ("name", "name"),
    ("start", "start"),
    ("goal", "goal"),
    ("world", "world"),
    ("world.bounds", "world.bounds"),
    ("formation", "formation"),
    ("formation.positions", "formation.positions"),
    ("world.obstacles.0.kind", "world.obstacles[0].kind"),
    ("world.obstacles.0.center", "world.obstacles[0].center"),
    ("world.obstacles.0.size_m", "world.obstacles[0].size_m"),
])
def test_missing_required_keys(path: str, key_path: str) -> None:
    err = bad(edit(path, DELETE), key_path)
    assert "missing required" in err.problem


def test_optional_tables_take_the_defaults() -> None:
    data = raw()
    for table in ("planner", "motion", "control", "vehicles"):
        del data[table]
    data["world"]["obstacles"][0].pop("angle_deg")
    del data["description"]
    m = parse_mission(data, "test.toml")
    assert m.planner.step_m == 2.0 and m.vehicles.sysids == () and m.description == ""


def test_random_block_errors() -> None:
    bad(edit("world.random.seeds", 3, "random_dense"), "world.random.seeds")
    bad(edit("world.random.count", 0, "random_dense"), "world.random.count")
    bad(edit("world.random.region", [0, 100, 0], "random_dense"), "world.random.region")
    bad(raw("random_dense"), "world.random.maps", map_index=20)
    bad(raw("u_trap"), "world.random", map_index=0)  # no random block to select from


def test_load_mission_file_errors(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="cannot read"):
        load_mission(tmp_path / "absent.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("schema_version = 1\nname = \n", encoding="utf-8")
    with pytest.raises(MissionError, match="not valid TOML") as info:
        load_mission(broken)
    assert info.value.source == str(broken)


def test_inflation_follows_the_formation_mode() -> None:
    m = parse_mission(edit("formation.shape_mode", "paper"), "test.toml")
    assert m.planner_inflation_m == pytest.approx(0.80) == planner_inflation_m(m.formation)


def test_readme_documents_every_key() -> None:
    text = (MISSIONS / "README.md").read_text(encoding="utf-8")
    toml_name = {"positions_m": "positions"}
    classes = (PlannerConfig, FormationConfig, MotionConfig, ControlConfig, VehiclesConfig, RandomMapSpec)
    keys = [toml_name.get(f.name, f.name) for c in classes for f in dataclasses.fields(c)]
    keys += ["schema_version", "name", "description", "start", "goal", "bounds", "kind", "center",
             "radius_m", "size_m", "angle_deg", "vertices"]
    missing = [k for k in keys if f"`{k}`" not in text]
    assert not missing, f"missions/README.md does not document {missing}"


def test_formation_design_errors_are_mission_errors() -> None:
    small = [[0.3 * x, 0.3 * y] for x, y in raw()["formation"]["positions"]]  # same stress, pairs < 1.6 m
    err = bad(edit("formation.positions", small), "formation.positions")
    assert "closer than" in err.problem
    err = bad(edit("formation.edges", [[1, 2], [1, 3]]), "formation.edges")
    assert "degree" in err.problem
    bad(edit("formation.leaders", [1, 2]), "formation.leaders")  # 2 leaders cannot fix a 2-D affine image
    bad(edit("formation.leaders", [2, 4, 6]), "formation.leaders")  # collinear (all at y = 2)


def test_negative_planner_seed() -> None:
    assert ">= 0" in bad(edit("planner.seed", -1), "planner.seed").problem


def test_set_replaces_a_mission_value_before_it_is_read(tmp_path: Path) -> None:
    path = MISSIONS / "u_trap.toml"
    base = load_mission(path)
    wider = load_mission(path, settings=["formation.separation_m=1.0", "formation.separation_margin_m = 0.6",
                                         'planner.algorithm="bi-rrt"'])
    assert (wider.formation.separation_m, wider.formation.separation_margin_m) == (1.0, 0.6)
    assert wider.planner.algorithm == "bi-rrt" and base.formation.separation_m == 1.5
    # the squeeze floors keep pairs separation_m + separation_margin_m apart: 1.6 m in both
    assert wider.formation.pair_distance_m == pytest.approx(base.formation.pair_distance_m)


@pytest.mark.parametrize(("setting", "key", "message"), [
    ("formation.separation_m", "--set", "expected KEY=VALUE"),
    ("formation.separation_m=x", "formation.separation_m", "is not a TOML value"),
    ("formation.separation_m=-1", "formation.separation_m", "must be"),
    ("formation.separation_mm=1", "formation.separation_mm", "unknown key"),
    ("world.obstacles.x=1", "world.obstacles", "not a table"),
    ("start=[1, 2]", "start", "cannot move where the vehicles start"),
    ("formation.positions=[[0, 0]]", "formation.positions", "cannot move where the vehicles start"),
])
def test_a_bad_set_names_the_key(setting: str, key: str, message: str) -> None:
    with pytest.raises(MissionError, match=message) as info:
        load_mission(MISSIONS / "u_trap.toml", settings=[setting])
    assert f": {key}: " in str(info.value)
