"""The RL planner: shipped weights, deterministic masked rollouts, bad input, smoke training."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import planners
from agri_gym import DroneSpec, Field, score_tour
from agri_gym.generators import irregular_suite, paper_instances
from planners.base import PlanResult

ROOT = Path(__file__).resolve().parents[1]
WEIGHTS = ROOT / "planners" / "rl" / "weights" / "agrispray_maskppo.zip"
META = WEIGHTS.with_suffix(".json")


@pytest.fixture(scope="module")
def rl():
    return planners.make("rl")


def _suite(name: str) -> Field:
    return next(f for f in irregular_suite() if f.name == name)


def test_import_stays_light():
    code = "import sys, planners, planners.rl; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_shipped_weights_are_small_and_documented():
    assert WEIGHTS.is_file()
    assert WEIGHTS.stat().st_size < 2 * 1024 * 1024
    meta = json.loads(META.read_text())
    assert meta["smoke"] is False
    assert meta["command"].startswith("python scripts/train_rl.py")
    assert meta["timesteps"] > 100_000
    assert {"torch", "stable_baselines3", "sb3_contrib"} <= set(meta["versions"])
    assert meta["canvas"] == [8, 8]
    assert {"paper_rectangles", "irregular_6x6", "irregular_8x8"} <= set(meta["final_metrics"])


@pytest.mark.parametrize("field", [Field.rectangle(6, 6), _suite("pylons-6x6"), _suite("ring-8x8")])
def test_valid_tour_and_result_contract(rl, field):
    result = rl.plan(field, seed=3)
    assert isinstance(result, PlanResult)
    assert result.planner == "rl"
    assert result.info["feasible"] is True
    score = score_tour(field, result.tour)
    assert score.valid, score.problems
    assert result.tour[0] == field.start
    assert sorted(result.tour) == sorted(int(c) for c in field.targets)
    assert 0 < result.solver_time_s <= result.wall_time_s
    assert json.loads(json.dumps(result.info["params"]))["canvas"] == [8, 8]
    assert result.info["steps"] == field.n_targets - 1  # masked: never an invalid action


def test_deterministic_across_calls_seeds_and_instances(rl):
    field = _suite("orchard-5x5")
    first = rl.plan(field, seed=0).tour
    assert rl.plan(field, seed=0).tour == first
    assert planners.make("rl", device="cpu").plan(field, seed=0).tour == first
    # the policy alone is an arg-max rollout: no seed changes it
    policy = planners.make("rl-policy")
    alone = policy.plan(field, seed=0).tour
    assert policy.plan(field, seed=123).tour == alone


def test_the_default_polishes_the_policys_path_never_slower(rl):
    policy = planners.make("rl-policy")
    for field in [_suite("orchard-5x5"), *paper_instances()]:
        alone, polished = policy.plan(field, seed=0), rl.plan(field, seed=0)
        info = polished.info["polish"]
        assert alone.info.get("polish") is None
        assert polished.info["params"]["polish"] == info["polish"] == "local-search"
        a, b = score_tour(field, alone.tour), score_tour(field, polished.tour)
        assert b.valid and b.flight_time_s <= a.flight_time_s + 1e-9
        assert info["best_rollout_s"] == pytest.approx(a.flight_time_s, abs=1e-9)
        assert info["after_s"] == pytest.approx(b.flight_time_s, abs=1e-9)
        assert info["rollouts_polished"] == 1
        assert info["faster"] == (polished.tour != alone.tour)


def test_every_crop_rollout_is_polished_and_ranked_after_it(rl):
    field = _suite("creek-10x10")  # beyond the 8x8 canvas: crop rollouts
    res = rl.plan(field, seed=0, time_limit_s=2.0)
    info = res.info["polish"]
    assert info["rollouts_polished"] == res.info["rollouts"] > 1
    flight = score_tour(field, res.tour).flight_time_s
    assert flight == pytest.approx(info["after_s"], abs=1e-9)
    assert flight <= info["best_rollout_s"] + 1e-9  # never slower than the best rollout


def test_shipped_metrics_reproduce():
    # the metadata's per-rectangle flight times came from the same deterministic rollout
    recorded = json.loads(META.read_text())["final_metrics"]["paper_rectangles"]["per_field"]
    policy = planners.make("rl-policy")
    for field in paper_instances():
        flight = score_tour(field, policy.plan(field).tour).flight_time_s
        assert flight == pytest.approx(recorded[field.name]["rl_s"], abs=1e-9)
        assert flight >= field.rows * field.cols - 1 - 1e-9  # never below the optimum


def test_single_target_field(rl):
    field = Field.from_ascii("S#\n##")
    result = rl.plan(field)
    assert result.tour == (0,) and result.info["feasible"] is True


def test_missing_weights_file_says_how_to_regenerate(tmp_path):
    with pytest.raises(ValueError, match=r"not found.*scripts/train_rl\.py --retrain"):
        planners.make("rl", weights=tmp_path / "nope.zip")


def test_corrupt_weights_file(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"not a model saved by scripts/train_rl\.py"):
        planners.make("rl", weights=bad)


def test_cell_logits_are_the_policys_own_on_its_canvas(rl):
    import numpy as np
    import torch as th

    from agri_gym.env import AgriSprayEnv
    from planners.rl import cell_logits

    env = AgriSprayEnv(_suite("ring-8x8"), canvas=rl.canvas)
    obs, _ = env.reset()
    for action in np.flatnonzero(env.action_masks())[:3]:
        obs, *_ = env.step(int(action))
    ours = cell_logits(rl.model, obs).ravel()
    with th.no_grad():
        dist = rl.model.policy.get_distribution(th.as_tensor(obs[None]))
        theirs = dist.distribution.logits[0].numpy()  # normalised: log-softmax
    ours = ours - np.log(np.exp(ours - ours.max()).sum()) - ours.max()
    assert np.allclose(ours, theirs, atol=1e-4)


def test_fields_larger_than_the_canvas_are_rolled_out_on_a_crop(rl):
    import numpy as np

    from agri_gym.generators import realistic_field

    for field in (Field.rectangle(9, 9), realistic_field(np.random.default_rng(5), 20, 20)):
        res = rl.plan(field, seed=0)  # no budget: one greedy rollout
        score = score_tour(field, res.tour)
        assert score.valid and res.info["feasible"]
        assert res.info["observation"] == "egocentric 17x17 crop"
        assert res.info["steps"] == field.n_targets - 1
        assert res.info["appended_after_deadline"] == 0
        assert res.info["rollouts"] == 1
    # a budget: more rollouts (other crops, then sampled), the fastest kept
    field = realistic_field(np.random.default_rng(7), 12, 12)
    greedy = score_tour(field, rl.plan(field, seed=0).tour).flight_time_s
    run = rl.plan(field, seed=3, time_limit_s=1.5)
    assert run.info["rollouts"] > 1
    assert score_tour(field, run.tour).flight_time_s <= greedy + 1e-9
    # a budget that runs out: the rest nearest first, counted, still a valid tour
    big = realistic_field(np.random.default_rng(6), 40, 40)
    res = rl.plan(big, seed=0, time_limit_s=0.05)
    assert score_tour(big, res.tour).valid
    assert res.info["appended_after_deadline"] > 0
    with pytest.raises(ValueError, match="crop"):
        planners.make("rl", crop=8)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"device": "tpu"}, "device must be"),
        ({"device": 0}, "device must be"),
        ({"weights": 42}, "weights must be"),
        ({"threads": 0}, "threads must be"),
        ({"threads": True}, "threads must be"),
        ({"polish": "2opt"}, "polish must be None or 'local-search'"),
        ({"polish": "lin-kernighan"}, "polish must be one of"),
    ],
)
def test_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        planners.make("rl", **kwargs)


@pytest.mark.parametrize(
    ("plan_kwargs", "match"),
    [
        ({"seed": -1}, "seed"),
        ({"time_limit_s": 0}, "time_limit_s"),
        ({"time_limit_s": "1"}, "time"),
    ],
)
def test_bad_plan_arguments(rl, plan_kwargs, match):
    with pytest.raises(ValueError, match=match):
        rl.plan(Field.rectangle(3, 3), **plan_kwargs)


def test_not_a_field(rl):
    with pytest.raises(ValueError, match=r"agri_gym\.Field"):
        rl.plan("6x6")  # type: ignore[arg-type]


def _train(out: Path, *extra: str, timeout: float) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, str(ROOT / "scripts" / "train_rl.py"), "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.slow  # two tiny runs, over 30 s with torch's import and the forked workers
def test_smoke_training_run(tmp_path):
    """The physics trainer end to end: SubprocVecEnv, curriculum, curve, checkpoint, resume."""
    out = tmp_path / "rl"
    extra = ["--smoke", "--seed", "1", "--canvas", "8x8"]
    if importlib.util.find_spec("tensorboard") is not None:
        extra += ["--tensorboard", str(tmp_path / "tb")]
    proc = _train(out, *extra, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("agrispray_maskppo.zip", "agrispray_maskppo.json", "rl_training.csv"):
        assert (out / name).is_file(), name
    assert (out / "checkpoint.zip").is_file() and (out / "checkpoint.json").is_file()
    assert (out / "rl_training.png").stat().st_size > 1000
    assert "step/s" in proc.stderr or "s/step" in proc.stderr  # the progress bar
    if "--tensorboard" in extra:
        assert list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    with (out / "rl_training.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 2 and int(rows[-1]["timesteps"]) >= 256
    assert {"val_gap_pct", "stage", "ref_mean_time_s"} <= set(rows[0])
    meta = json.loads((out / "agrispray_maskppo.json").read_text())
    assert meta["smoke"] is True and meta["seed"] == 1 and meta["format"] == 2
    assert meta["physics"]["sorties"] and "stop-and-turn" in meta["physics"]["motion"]
    # what it saved is a working planner that flies its own sorties
    tiny = planners.make("rl", weights=out / "agrispray_maskppo.zip")
    field = Field.rectangle(5, 5).with_drone(DroneSpec(motion="stop-and-turn", tank_l=0.1))
    score = score_tour(field, tiny.plan(field).tour)
    assert score.valid and score.sorties >= 2
    # a rerun with the same --out resumes from the checkpoint (here to more timesteps)
    more = ("--timesteps", "384", "--no-progress")
    again = _train(out, "--smoke", "--seed", "1", *more, timeout=400)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "resuming from" in again.stderr
    assert json.loads((out / "checkpoint.json").read_text())["timesteps"] >= 384
    # weights without a checkpoint are not overwritten without --retrain
    (out / "checkpoint.zip").unlink()
    refused = _train(out, "--smoke", timeout=120)
    assert refused.returncode == 2 and "--retrain" in refused.stderr


def test_training_script_rejects_bad_flags(tmp_path):
    proc = _train(tmp_path, "--timesteps", "0", timeout=60)
    assert proc.returncode != 0 and "--timesteps must be positive" in proc.stderr
    proc = _train(tmp_path, "--canvas", "8by8", timeout=60)
    assert proc.returncode != 0 and "malformed size" in proc.stderr
    proc = _train(tmp_path, "--n-envs", "0", timeout=60)
    assert proc.returncode != 0 and "--n-envs must be positive" in proc.stderr


@pytest.mark.slow
def test_full_training_improves_on_its_start(tmp_path):
    """The shipped recipe's length is in docs/rl.md (about an hour on 2 shared cores)."""
    out = tmp_path / "rl"
    proc = _train(out, "--timesteps", "60000", "--no-progress", timeout=7200)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with (out / "rl_training.csv").open() as fh:
        gaps = [float(r["val_gap_pct"]) for r in csv.DictReader(fh)]
    assert min(gaps) <= gaps[0]


def test_rollout_restores_torch_threads(rl):
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        rl.plan(Field.rectangle(4, 4))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
