"""The RL planner under the real physics: the physics policy, its metadata, the warnings."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.env import AgriSprayEnv
from agri_gym.generators import realistic_field
from planners.missions.splitting import split
from planners.rl import DEFAULT_WEIGHTS, RLPlanner, load_model, policy_class, warm_start
from planners.rl.planner import KICKABLE
from planners.rl.policy import PHYSICS_WEIGHTS
from planners.search import TurnDescent

pytest.importorskip("sb3_contrib")


def _physics_model(canvas: tuple[int, int]):  # type: ignore[no-untyped-def]
    from sb3_contrib import MaskablePPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make() -> AgriSprayEnv:
        return AgriSprayEnv(Field.rectangle(*canvas), observation="physics")

    model = MaskablePPO(
        policy_class(),
        DummyVecEnv([make]),
        n_steps=16,
        batch_size=16,
        seed=0,
        device="cpu",
        policy_kwargs={"features_extractor_kwargs": {"channels": 32, "blocks": 4}},
    )
    warm_start(model, load_model(DEFAULT_WEIGHTS, "cpu"))
    return model


@pytest.fixture(scope="module")
def physics_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("physics") / "policy.zip"
    _physics_model((8, 8)).save(str(out))
    meta = {"format": 2, "physics": {"motion": ["paper", "stop-and-turn"], "sorties": True}}
    out.with_suffix(".json").write_text(json.dumps(meta))
    return out


def _mission_field(n: int = 8, seed: int = 0) -> Field:
    base = realistic_field(np.random.default_rng(seed), n, n)
    tank = float(base.target_dose_l.sum()) / 3.0
    return base.with_drone(DroneSpec(6.0, motion="stop-and-turn", tank_l=tank, turnaround_s=30.0))


def test_warm_start_is_the_canvas_policy_under_the_paper_model(physics_weights: Path) -> None:
    field = realistic_field(np.random.default_rng(4), 8, 8)
    old = planners.make("rl-policy").plan(field).tour
    # the policies alone: rl's default would also descend the physics rollout's order
    new = planners.make("rl-policy", weights=physics_weights).plan(field).tour
    assert new == old


def test_physics_policy_plans_its_own_sorties(physics_weights: Path) -> None:
    rl = planners.make("rl", weights=physics_weights)
    assert rl.handles_limits
    for n in (8, 12):  # on its canvas, and on a bigger field (fully convolutional)
        field = _mission_field(n)
        result = rl.plan(field, seed=0)
        score = score_tour(field, result.tour)
        assert score.valid, score.problems
        assert score.sorties >= 3
        assert result.info["policy"]["observation"] == "physics"
        assert result.info["policy"]["physics_mismatch"] is None
        assert result.info["observation"] == "physics"


@pytest.mark.parametrize("kick_share", [0.0, 0.5, 1.0])
def test_physics_policy_uses_the_budget(physics_weights: Path, kick_share: float) -> None:
    rl = RLPlanner(weights=physics_weights, kick_share=kick_share)
    field = _mission_field(8, seed=1)
    # no budget: the greedy rollout, its descent and split, nothing else
    plain = rl.plan(field)
    once = score_tour(field, plain.tour).mission_time_s
    assert plain.info["rollouts"] == 1 and "kicks" not in plain.info
    result = rl.plan(field, seed=3, time_limit_s=3.0)
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    assert score.mission_time_s <= once + 1e-9
    assert result.wall_time_s <= 3.0 * 1.1
    # the sampled rollouts get what the kicks leave them
    assert (result.info["rollouts"] >= 2) == (kick_share < 1.0)
    if kick_share == 0.0:
        assert "kicks" not in result.info
    else:
        kicks = result.info["kicks"]
        assert kicks["kicks"] > 0 and 0 <= kicks["kept"] <= kicks["kicks"]
    if kick_share == 1.0:  # the greedy rollout's plan, or its kicked order where faster
        assert ("kicked" in result.info["best"]) == (score.mission_time_s < once - 1e-9)


def test_where_nothing_can_be_kicked_the_rollouts_keep_the_whole_budget(
    physics_weights: Path,
) -> None:
    small = _mission_field(8, seed=1)
    tiny = Field.rectangle(3, 3, drone=DroneSpec(6.0, motion="stop-and-turn"))
    assert tiny.n_targets < KICKABLE <= small.n_targets
    # no order to kick (the policy alone), or too few targets to kick: all rollouts
    for rl, field in ((RLPlanner(weights=physics_weights, kick_share=1.0, polish=None), small),
                      (RLPlanner(weights=physics_weights, kick_share=1.0), tiny)):  # fmt: skip
        result = rl.plan(field, seed=0, time_limit_s=1.0)
        assert score_tour(field, result.tour).valid
        assert result.info["rollouts"] >= 2 and "kicks" not in result.info


def test_bad_kick_shares_are_refused(physics_weights: Path) -> None:
    for share in (-0.5, 1.01, True, "all", np.float64("nan")):
        with pytest.raises(ValueError, match="kick_share"):
            RLPlanner(weights=physics_weights, kick_share=share)  # type: ignore[arg-type]
    assert RLPlanner(weights=physics_weights, kick_share=np.float32(0.25)).kick_share == 0.25


def test_the_default_descends_each_rollouts_order_splits_it_and_keeps_the_faster(
    physics_weights: Path,
) -> None:
    won = 0
    for seed in (0, 1, 2):
        field = _mission_field(8, seed=seed)
        alone = planners.make("rl-policy", weights=physics_weights).plan(field, seed=0)
        result = planners.make("rl", weights=physics_weights).plan(field, seed=0)
        own = score_tour(field, alone.tour)
        score = score_tour(field, result.tour)
        assert own.valid and score.valid, (own.problems, score.problems)
        order = [field.start, *(c for c in alone.tour[1:] if c != field.start)]
        again = score_tour(field, split(field, order)).mission_time_s
        # the same greedy rollout: its order descended by the turn-aware descent (which is
        # deterministic) and split, or the policy's own sorties, the faster
        descended = TurnDescent(field)(field.target_position[order])
        ours = split(field, [int(c) for c in field.targets[descended.order]])
        ours_s = score_tour(field, ours).mission_time_s
        assert score.mission_time_s == pytest.approx(min(own.mission_time_s, ours_s), rel=1e-12)
        assert result.tour == (ours if ours_s < own.mission_time_s else alone.tour)
        assert result.info["resplit"] == int(ours_s < own.mission_time_s)
        assert result.info["descent_moves"] == descended.moves
        assert score.mission_time_s <= min(own.mission_time_s, again) + 1e-9
        won += result.info["resplit"]
        assert "resplit" not in alone.info or alone.info["resplit"] == 0
    assert won >= 2  # the warm-started policy's orders leave turns the descent takes out


def test_an_untrained_physics_warns_or_raises() -> None:
    field = Field.rectangle(5, 5).with_drone(DroneSpec(motion="stop-and-turn"))
    canvas = {"weights": DEFAULT_WEIGHTS}  # the canvas policy alone, trained under "paper"
    with pytest.warns(UserWarning, match="not trained for this field's motion 'stop-and-turn'"):
        result = planners.make("rl", **canvas).plan(field)
    assert "stop-and-turn" in result.info["policy"]["physics_mismatch"]
    with pytest.raises(ValueError, match="not trained for"):
        planners.make("rl", strict_physics=True, **canvas).plan(field)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        planners.make("rl", **canvas).plan(Field.rectangle(5, 5))  # the paper's: no warning


@pytest.mark.skipif(not PHYSICS_WEIGHTS.is_file(), reason="no shipped physics policy")
def test_the_shipped_policies_are_picked_by_the_fields_physics() -> None:
    rl = planners.make("rl")
    assert rl.handles_limits
    field = _mission_field(8)
    result = rl.plan(field)
    assert result.info["policy"]["observation"] == "physics"
    assert result.info["policy"]["weights"].endswith("agrispray_physics.zip")
    assert result.info["policy"]["physics_mismatch"] is None
    assert score_tour(field, result.tour).valid
    paper = rl.plan(Field.rectangle(5, 5))
    assert paper.info["policy"]["observation"] == "canvas"


def test_weights_of_another_format_name_both_versions(tmp_path: Path) -> None:
    weights = tmp_path / "policy.zip"
    weights.write_bytes(DEFAULT_WEIGHTS.read_bytes())
    weights.with_suffix(".json").write_text(json.dumps({"format": 7}))
    with pytest.raises(ValueError, match=r"weights format 7.*reads formats 1 to 2"):
        RLPlanner(weights=weights)
    with pytest.raises(ValueError, match="strict_physics must be a bool"):
        RLPlanner(strict_physics="yes")  # type: ignore[arg-type]


@pytest.mark.skipif(not PHYSICS_WEIGHTS.is_file(), reason="no shipped physics policy")
def test_the_shipped_physics_policy_is_small_and_documented() -> None:
    assert PHYSICS_WEIGHTS.stat().st_size < 2 * 1024 * 1024
    meta = json.loads(PHYSICS_WEIGHTS.with_suffix(".json").read_text())
    assert meta["format"] == 2 and meta["observation"] == "physics" and not meta["smoke"]
    assert meta["physics"]["sorties"] and "stop-and-turn" in meta["physics"]["motion"]
    assert "scripts/train_rl.py" in meta["command"] and meta["timesteps"] >= 20_000
    assert {"torch", "stable_baselines3", "sb3_contrib"} <= set(meta["versions"])


@pytest.mark.skipif(not PHYSICS_WEIGHTS.is_file(), reason="no shipped physics policy")
@pytest.mark.parametrize("tank", [False, True])
def test_a_physics_rollout_too_long_for_the_budget_gives_way_to_the_canvas_policy(
    tank: bool,
) -> None:
    from planners.rl.rollout import PHYSICS_SHARE, physics_rollout_estimate_s

    # a parcel the time-limit bench found: 2,851 targets took 11.6 s for a 1 s budget
    field = _mission_field(24) if tank else realistic_field(np.random.default_rng(3), 24, 24)
    field = field if tank else field.with_drone(DroneSpec(motion="stop-and-turn"))
    limit = 0.2
    assert physics_rollout_estimate_s(field) > PHYSICS_SHARE * limit
    result = planners.make("rl").plan(field, seed=0, time_limit_s=limit)
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    assert "physics policy's rollout" in result.info["fallback"]
    assert result.info["policy"]["observation"] == "canvas"
    assert ("split" in result.info["fallback"]) == tank
    roomy = planners.make("rl").plan(field, seed=0, time_limit_s=1.0)
    assert physics_rollout_estimate_s(field) <= PHYSICS_SHARE * 1.0
    assert "fallback" not in roomy.info and roomy.info["policy"]["observation"] == "physics"


@pytest.mark.skipif(not PHYSICS_WEIGHTS.is_file(), reason="no shipped physics policy")
def test_rl_as_a_fleet_planner_flies_the_fleet_env_without_conflict() -> None:
    pytest.importorskip("pettingzoo")
    from agri_gym.env.fleet_env import AgriSprayFleetEnv, replay_fleet
    from agri_gym.fleet import FleetSpec
    from planners.fleet import score_fleet_plan

    field = _mission_field(8, seed=2)
    plan = planners.plan_fleet(field, "rl", 2, seed=0, time_limit_s=4.0)
    score = score_fleet_plan(field, plan, FleetSpec(2))
    assert score.valid and not score.conflicts, score.problems
    env = AgriSprayFleetEnv(field, n_drones=2, start_s=plan.start_s, launches_s=plan.launches_s)
    assert replay_fleet(env, plan.tours) == pytest.approx(score.makespan_s, rel=1e-12)
    assert env.score is not None and env.score.valid and not env.score.conflicts
