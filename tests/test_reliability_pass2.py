"""Issue 26, hardening pass 2: ``TetheredStair-v0``'s ``reset(options=...)`` refuses
anything but a dict of free integer cells, with a ValueError naming the option (row 15);
``RiskAwarePlanner(traverse="exact")`` times out under its own name (row 16)."""

from __future__ import annotations

import re

import gymnasium as gym
import numpy as np
import pytest
from test_planners import Mud  # noqa: E402  (tests/ is on sys.path under pytest)

import envs  # noqa: F401  (registers TetheredStair-v0)
import risk
from envs.config import load_config
from envs.scene import Scene
from envs.tethered_stair import TetheredStairEnv
from planners import ExactTetherPlanner, PlanningTimeout, RiskAwarePlanner


@pytest.fixture(scope="module")
def env():
    e = gym.make("TetheredStair-v0").unwrapped
    yield e
    e.close()


# -- row 15: reset options ---------------------------------------------------------------------
@pytest.mark.parametrize("options", [5, [], "start", (("start", (2, 8, 18)),), np.zeros(3)], ids=repr)
def test_reset_options_that_are_not_a_dict_name_options(env, options):
    """Issue 26 row 15: ``reset(options=5)`` raised a raw TypeError (and ``[]`` passed
    silently); anything but None or a dict is a ValueError naming ``options`` and its keys."""
    with pytest.raises(ValueError, match=r"^options must be None or a dict") as e:
        env.reset(seed=0, options=options)
    assert "'start'" in str(e.value) and "'goal'" in str(e.value)


@pytest.mark.parametrize("key", ["start", "goal"])
@pytest.mark.parametrize("cell", [np.array([True] * 3), np.array([True, False, True]), (True, 8, 18),
                                  [np.True_, 8, 18], np.array([True, 8, 18], dtype=object), True, np.bool_(True)],
                         ids=repr)
def test_reset_refuses_bool_cells(env, key, cell):
    """Issue 26 row 15: ``options={"start": np.array([True] * 3)}`` was taken as cell
    (1, 1, 1); bools (Python, numpy, bool arrays, bools inside a tuple) are refused with a
    ValueError naming ``options['start']`` / ``options['goal']`` and saying what is allowed."""
    with pytest.raises(ValueError, match=rf"^options\['{key}'\] must be a free cell") as e:
        env.reset(seed=0, options={key: cell})
    assert "not bool" in str(e.value) and "integer" in str(e.value)


def test_reset_still_takes_integer_cells(env):
    """Issue 26 row 15 (unchanged part): ints, numpy ints and integral floats are still cells."""
    for cell in [(2, 8, 18), np.array([2, 8, 18]), (np.int64(2), 8, 18), (2.0, 8.0, 18.0)]:
        _, info = env.reset(seed=0, options={"start": cell, "goal": (4, 8, 18)})
        assert info["cell"] == (2, 8, 18) and env.goal == (4, 8, 18)


@pytest.mark.parametrize("cell", [("a", "b", "c"), (10**30, 0, 0), [[1], 2, 3], (None, 8, 18)], ids=repr)
@pytest.mark.parametrize("key", ["start", "goal"])
def test_reset_unconvertible_cells_name_the_option(env, key, cell):
    """Issue 26 row 15: cells numpy cannot convert (strings, huge ints, ragged lists) raised
    a raw TypeError / numpy ValueError; now a ValueError naming ``options[key]``."""
    with pytest.raises(ValueError, match=rf"^options\['{key}'\] must be a free cell"):
        env.reset(seed=0, options={key: cell})


def test_reset_refuses_a_start_at_the_goal(env):
    """Issue 26 row 15: an episode started at its goal was not terminated (and could not be:
    reset returns no ``terminated``); such a reset is a ValueError naming where start and
    goal came from, and the env stays usable."""
    sc = env.scene
    cases = [({"start": sc.goal_cell}, "options['start']", "the config's scene.goal"),
             ({"goal": sc.start_cell}, "the config's scene.start", "options['goal']"),
             ({"start": (4, 8, 18), "goal": np.array([4, 8, 18])}, "options['start']", "options['goal']")]
    for options, src_start, src_goal in cases:
        with pytest.raises(ValueError, match=r"^start \(\d+, \d+, \d+\) .*equals the goal") as e:
            env.reset(seed=0, options=options)
        assert src_start in str(e.value) and src_goal in str(e.value)
    _, info = env.reset(seed=0, options={"start": (4, 8, 18)})
    assert info["cell"] == (4, 8, 18) and env.goal == sc.goal_cell


def test_env_docstring_documents_the_start_at_goal_rule():
    """Issue 26 row 15: the env's manual says a start at the goal is refused."""
    doc = TetheredStairEnv.__doc__
    starting = doc.split("## Starting State")[1].split("## Episode End")[0]
    assert "A start equal to the goal is refused" in starting and "bools are refused" in starting


# -- row 16: the timeout names the planner the user built -------------------------------------------
EXACT = "RiskAwarePlanner(traverse='exact')"


def test_exact_mode_timeout_names_risk_aware_planner_on_the_stair_scene():
    """Issue 26 row 16: ``RiskAwarePlanner(traverse="exact", time_limit=...)`` timing out
    named ``ExactTetherPlanner``; it names the planner the user built. ``time_limit`` is in
    seconds: 1 ms is far below the set-up of the exact search on the stairwell (~1 s)."""
    scene = Scene(load_config())
    els = risk.paper_elements(scene.feature_context)
    planner = RiskAwarePlanner(scene.grid, els, traverse="exact", time_limit=1e-3)
    with pytest.raises(PlanningTimeout, match=rf"^{re.escape(EXACT)} exceeded its time_limit=0.001 s") as e:
        planner.plan(scene.start_cell, scene.goal_cell)
    assert e.value.planner == EXACT and "ExactTetherPlanner" not in str(e.value)
    assert e.value.time_limit == 1e-3 and e.value.elapsed >= 1e-3
    with pytest.raises(PlanningTimeout) as e:  # the planner built directly keeps its own name
        ExactTetherPlanner(scene.grid, els, time_limit=1e-3).plan(scene.start_cell, scene.goal_cell)
    assert e.value.planner == "ExactTetherPlanner"


def test_exact_mode_timeout_in_the_label_search_names_risk_aware_planner():
    """Issue 26 row 16: the same for the Python label search of exact mode (a custom
    traverse element), stopped inside its loop."""
    grid = risk.OccupancyGrid(np.zeros((60, 60), bool))
    mud = Mud({(i, j) for i in range(60) for j in range(60) if (7 * i + 3 * j) % 5 == 0},
              base=0.01, mud=0.02, per_mud=0.1)
    planner = RiskAwarePlanner(grid, [mud], 8, traverse="exact", time_limit=0.02)
    with pytest.raises(PlanningTimeout) as e:
        planner.plan((0, 0), (59, 59))
    assert e.value.planner == EXACT and str(e.value).startswith(f"{EXACT} exceeded its time_limit=0.02 s")
    assert e.value.expansions > 0


def test_random_rl_goals_never_include_the_start():
    """Issue 26 row 15 (follow-up): the env now refuses a start at its goal, so the RL job's
    "random" tasks must not draw the start cell as a goal (seeds 11 and 63 did)."""
    from training.train_rl import task_goals

    scene = envs.Scene(envs.load_config())
    for seed in (11, 63, 0, 1):
        goals = task_goals(scene, ["random"], np.random.default_rng(seed), n_random=200)
        assert len(goals) == 200 and tuple(scene.start_cell) not in goals
