"""Issue 12, the obstacle row of the combination matrix: the obstacle controllers (empc, rempc) x
obstacle kinds (sphere, bounded cylinder, unbounded cylinder = pillar, prism) x placements (on the path
dead centre, beside it, below it so the load must clear it, several in a row). Each flight must end
`completed` with a clearance > 0 over the body balls (B, rotors with propellers) and the load, within
0.35 m of the reference's end. The missions: tests/support/obstacle_matrix.py. The full grid is slow
(`-m slow`); the default suite flies the two faults of issue 12 (fault 4) and one planar case on a
shorter path, and checks that controllers which ignore obstacles now collide (fault 5).

Cells that make no sense are stated, not skipped silently: an unbounded cylinder cannot lie below the
path (`NOT_APPLICABLE`), and the REMPC, planar, flies round an obstacle below the path instead of over
it (`PLANAR_NOTE`; asserted in `test_rempc_goes_round_what_lies_below_the_path`).
"""

from __future__ import annotations

import pytest
from support.obstacle_matrix import (
    CONTROLLERS,
    END_TOLERANCE_M,
    NOT_APPLICABLE,
    PLANAR_NOTE,
    cells,
    fly_cell,
    mission_data,
    obstacles,
    straight_mission,
)

from bridge.cli import main

SHORT = {"line_s": 15.0, "end": (6.0, 0.0, 1.5)}  # 6 m in 15 s, the obstacle at x = 3 m (the quick cases)


def _assert_passes(r):
    assert r.outcome == "completed", r.detail
    assert r.clearance_m > 0.0, r
    assert r.end_error_m < END_TOLERANCE_M, r


def test_empc_passes_a_pillar_dead_centre():
    """Fault 4: an unbounded cylinder of radius 0.45 m on the path put B inside it for 41 control steps
    (the tangent plane faced the EMPC, which pushed through); now it goes round with its whole body."""
    mission = straight_mission(obstacles("pillar", "centre", x=3.0), name="pillar_centre_short", **SHORT)
    r = fly_cell("empc", "pillar", "centre", mission)
    _assert_passes(r)
    assert r.max_lateral_m > 0.45 + 0.41  # beside the pillar with the aircraft's ball
    assert r.solver_failures == 0


def test_empc_passes_a_box_reaching_half_across_the_path():
    """Fault 4: a prism reaching half across the path (its edge on the path) made the plant leave its
    state bounds; now the EMPC goes round it on the open side."""
    box = [{"kind": "prism", "vertices": [[2.5, -1.0], [3.5, -1.0], [3.5, 0.0], [2.5, 0.0]]}]
    mission = straight_mission(box, name="half_box_short", **SHORT)
    r = fly_cell("empc", "prism", "half across", mission)
    _assert_passes(r)
    assert r.solver_failures == 0


def test_rempc_goes_round_what_lies_below_the_path():
    """The REMPC is planar (its cascade holds the altitude): a box under the path that the load would
    hit is a full-height disc to it, and it flies round it instead of over it."""
    mission = straight_mission(obstacles("prism", "below", x=3.0), name="box_below_short", **SHORT)
    r = fly_cell("rempc", "prism", "below", mission)
    _assert_passes(r)
    assert r.max_climb_m < 0.1  # it did not climb
    assert r.max_lateral_m > 0.5 + 0.41  # it went round the box's half width with the aircraft's ball


def test_rempc_refuses_to_rest_over_an_obstacle(tmp_path, capsys):
    """A reference that ends over a low box (which the EMPC flies over or round): the planar REMPC cannot
    hold that point, so `tiltrotor fly` refuses before flying, with one line and exit code 2."""
    import yaml

    box = obstacles("prism", "below", x=6.0)  # under the end of the 6 m path
    path = tmp_path / "ends_over_a_box.yaml"
    path.write_text(yaml.safe_dump(mission_data(box, "ends_over_a_box", **SHORT)))
    assert main(["fly", str(path), "--controller", "rempc", "--quiet"]) == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "over or under obstacles[0]" in lines[0]
    assert "outcome" not in out  # nothing was flown


def test_cells_that_make_no_sense_say_why():
    assert ("pillar", "below") in NOT_APPLICABLE
    with pytest.raises(ValueError, match="spans every height"):
        obstacles("pillar", "below")
    assert "planar" in PLANAR_NOTE and "round" in PLANAR_NOTE


def test_a_controller_that_ignores_obstacles_collides_and_says_so_first(capsys):
    """Fault 5: lti-mpc flies straight at the spheres of ch4_obstacles: the flight ends in `collision`
    (exit code 1, not 0 with hundreds of no-fly violations), and one warning line comes before it."""
    code = main(["fly", "ch4_obstacles", "--controller", "lti-mpc", "--quiet"])
    out, err = capsys.readouterr()
    assert code == 1
    assert "outcome: collision (body point B touched obstacles[0]" in out
    assert "collisions 1" in out
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "lti-mpc does not avoid obstacles" in warnings[0]


def _grid():
    params = []
    for controller, kind, placement in cells(CONTROLLERS):
        marks = [pytest.mark.slow]
        if (kind, placement) in NOT_APPLICABLE:
            marks.append(pytest.mark.skip(reason=f"not applicable: {NOT_APPLICABLE[(kind, placement)]}"))
        params.append(pytest.param(controller, kind, placement, marks=marks, id=f"{controller}-{kind}-{placement}"))
    return params


@pytest.mark.parametrize(("controller", "kind", "placement"), _grid())
def test_matrix(controller, kind, placement):
    r = fly_cell(controller, kind, placement)
    _assert_passes(r)
    if controller == "rempc" and placement == "below":  # PLANAR_NOTE
        assert r.max_climb_m < 0.1


@pytest.mark.slow
def test_empc_climbs_over_a_wide_low_box():
    """A box 0.8 m high and 5 m wide under the path: going round costs 2.6 m sideways, going over 0.36 m
    up for the load (at 0.25 m/s): the EMPC's detour is up, and the load clears the box's top."""
    wide = [{"kind": "prism", "vertices": [[2.5, -2.5], [3.5, -2.5], [3.5, 2.5], [2.5, 2.5]], "z_max": 0.8}]
    r = fly_cell("empc", "prism", "wide below", straight_mission(wide, name="wide_low_box", **SHORT))
    _assert_passes(r)
    assert r.max_lateral_m < 0.2 and r.max_climb_m > 0.8 + 0.06 - 0.5  # over it, not round it


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["lti-mpc", "lti-mpc-short", "ltv-mpc", "rmpc", "stabiliser"])
def test_controllers_that_ignore_obstacles_collide_on_ch4_obstacles(controller):
    """They fly the reference through the first sphere (inner-loop alone holds its position: it does not
    track x, y, and meets nothing)."""
    from bridge.flight import fly
    from missions import load_mission, resolve_mission

    result = fly(load_mission(resolve_mission("ch4_obstacles")), controller)
    assert result.summary["outcome"] == "collision", result.summary["outcome_detail"]
    assert result.summary["collisions"] == 1 and result.summary["collision"]["obstacle"] == 0
