"""Issue 19, group 5 for training: `idol train / finetune / eval` (and `python -m idol_core.train`)
check their numbers at parse time (idol_core/argtypes.py, the caps in idol_core/limits.py) and
every value of a config file or `--set` (train/config.py) before any work: one line, exit 2, no
run folder. Cases run in this process (through the CLIs' main functions)."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from hostile import assert_one_line_error, idol, idol_here, run_main_here

T = ["train", "--preset", "tiny_cpu", "--data", "synthetic:2:16x16", "-o", "{out}"]
F = ["finetune", "--from", "tiny", "--data", "synthetic:2:16x16", "-o", "{out}"]
E = ["eval", "--data", "synthetic:2:16x16", "-o", "{out}"]

ARG_CASES = {
    # id: (argv after `idol`, words the error line must contain)
    "train-max-steps-0": (T + ["--max-steps", "0"], ["--max-steps", "[1, 10000000]"]),
    "train-max-steps-huge": (T + ["--max-steps", "99999999999"], ["--max-steps"]),
    "train-max-steps-float": (T + ["--max-steps", "1e3"], ["--max-steps", "whole number"]),
    "train-stop-at-0": (T + ["--stop-at", "0"], ["--stop-at"]),
    "train-device-gpu": (T + ["--device", "gpu"], ["--device"]),
    "train-device-cuda-cpu-torch": (T + ["--device", "cuda:0"], ["cuda"]),
    "train-synthetic-0-subjects": (["train", "--preset", "tiny_cpu", "--data", "synthetic:0", "-o", "{out}"],
                                   ["--data", "N must be"]),
    "train-synthetic-0x0": (["train", "--preset", "tiny_cpu", "--data", "synthetic:2:0x0", "-o", "{out}"],
                            ["--data", "image sides"]),
    "train-synthetic-resolution-huge": (["train", "--preset", "tiny_cpu", "--data", "synthetic:2:99999x16", "-o",
                                         "{out}"], ["--data", "4096"]),
    "train-synthetic-text": (["train", "--preset", "tiny_cpu", "--data", "synthetic:many", "-o", "{out}"], ["--data"]),
    "train-set-lr-nan": (T + ["--set", "optim.lr=NaN"], ["optim.lr"]),
    "train-set-lr-negative": (T + ["--set", "optim.lr=-1"], ["optim.lr"]),
    "train-set-lr-inf": (T + ["--set", "optim.lr=1e999"], ["optim.lr"]),
    "train-set-batch-huge": (T + ["--set", "optim.batch_size=100000"], ["optim.batch_size", "256"]),
    "train-set-batch-0": (T + ["--set", "optim.batch_size=0"], ["optim.batch_size"]),
    "train-set-steps-float": (T + ["--set", "optim.max_steps=1e30"], ["max_steps", "integer"]),
    "train-set-unknown-key": (T + ["--set", "optim.speed=3"], ["speed"]),
    "train-set-deep-json": (T + ["--set", "optim.lr=" + "[" * 5000 + "]" * 5000], ["nested"]),
    "train-set-no-equals": (T + ["--set", "optim.lr"], ["KEY=VALUE"]),
    "finetune-steps-0": (F + ["--steps", "0"], ["--steps"]),
    "finetune-steps-negative": (F + ["--steps", "-5"], ["--steps"]),
    "finetune-lr-nan": (F + ["--lr", "nan"], ["--lr", "finite"]),
    "finetune-lr-0": (F + ["--lr", "0"], ["--lr"]),
    "finetune-lr-5": (F + ["--lr", "5"], ["--lr", "(0, 1]"]),
    "eval-views-text": (E + ["--views", "x"], ["--views"]),
    "eval-views-negative": (E + ["--views", "-1"], ["--views"]),
    "eval-views-empty": (E + ["--views", ","], ["--views"]),
    "eval-refine-steps-negative": (E + ["--refine-steps", "-1"], ["--refine-steps"]),
    "eval-refine-steps-huge": (E + ["--refine-steps", "1000000000"], ["--refine-steps"]),
    "eval-num-gaussians-0": (E + ["--num-gaussians", "0"], ["--num-gaussians"]),
    "eval-num-gaussians-huge": (E + ["--num-gaussians", "100000000"], ["--num-gaussians", "2000000"]),
    "eval-seed-negative": (E + ["--seed", "-1"], ["--seed"]),
    "eval-max-subjects-negative": (E + ["--max-subjects", "-1"], ["--max-subjects"]),
    "eval-grid-subjects-huge": (E + ["--grid-subjects", "1000"], ["--grid-subjects"]),
    "eval-device-tpu": (E + ["--device", "tpu"], ["--device"]),
    "eval-device-cuda-cpu-torch": (E + ["--device", "cuda"], ["cuda"]),
    "eval-synthetic-0": (["eval", "--data", "synthetic:0", "-o", "{out}"], ["--data"]),
}

CONFIGS = {
    # id: (config file text, words of the error line)
    "lr-1e999": ('{"base": "tiny_cpu", "optim": {"lr": 1e999}}', ["out of range"]),
    "lr-nan": ('{"base": "tiny_cpu", "optim": {"lr": NaN}}', ["NaN"]),
    "lr-text": ('{"base": "tiny_cpu", "optim": {"lr": "fast"}}', ["optim.lr", "number"]),
    "lr-huge": ('{"base": "tiny_cpu", "optim": {"lr": 1000}}', ["optim.lr"]),
    "batch-0": ('{"base": "tiny_cpu", "optim": {"batch_size": 0}}', ["optim.batch_size"]),
    "batch-huge": ('{"base": "tiny_cpu", "optim": {"batch_size": 100000000}}', ["optim.batch_size"]),
    "steps-huge": ('{"base": "tiny_cpu", "optim": {"max_steps": 100000000000, "decay_steps": 100000000000}}',
                   ["max_steps"]),
    "steps-bool": ('{"base": "tiny_cpu", "optim": {"max_steps": true}}', ["max_steps", "integer"]),
    "betas-1.5": ('{"base": "tiny_cpu", "optim": {"betas": [0.9, 1.5]}}', ["betas"]),
    "betas-three": ('{"base": "tiny_cpu", "optim": {"betas": [0.9, 0.9, 0.9]}}', ["betas", "2 values"]),
    "grad-clip-negative": ('{"base": "tiny_cpu", "optim": {"grad_clip": -1}}', ["grad_clip"]),
    "loss-negative": ('{"base": "tiny_cpu", "loss": {"mse": -1}}', ["loss.mse"]),
    "render-factor-huge": ('{"base": "tiny_cpu", "data": {"render_factor": 1000}}', ["render_factor"]),
    "views-0": ('{"base": "tiny_cpu", "data": {"supervise_views": 0}}', ["supervise_views"]),
    "gaussians-huge": ('{"base": "tiny_cpu", "num_gaussians": 10000000000}', ["num_gaussians", "2000000"]),
    "seed-negative": ('{"base": "tiny_cpu", "seed": -1}', ["seed"]),
    "synthetic-5x5": ('{"base": "tiny_cpu", "data": {"root": "synthetic:2:5x5"}}', ["data.root", "16"]),
    "synthetic-0": ('{"base": "tiny_cpu", "data": {"root": "synthetic:0"}}', ["data.root", "N must be"]),
    "unknown-preset": ('{"base": "huge"}', ["preset"]),
    "unknown-key": ('{"base": "tiny_cpu", "optim": {"speed": 1}}', ["speed"]),
    "a-list": ("[1, 2]", ["object"]),
    "deep-100000": ('{"a":' * 100_000 + "1" + "}" * 100_000, ["nested", "64"]),
    "not-json": ("{optim: fast}", ["JSON"]),
    "not-utf8": (b"\xff\xfe{}", ["UTF-8"]),
    "toml-bad": ("optim = [", ["TOML"]),
}


def _fill(argv, out: Path) -> list[str]:
    return [a.replace("{out}", str(out)) for a in argv]


@pytest.mark.parametrize("case", sorted(ARG_CASES))
def test_training_arguments(case, tmp_path):
    argv, words = ARG_CASES[case]
    out = tmp_path / "run"
    assert_one_line_error(idol_here(*_fill(argv, out)), *words)
    assert not out.exists()


@pytest.mark.parametrize("case", sorted(CONFIGS))
def test_training_config_values(case, tmp_path):
    text, words = CONFIGS[case]
    path = tmp_path / ("train.toml" if case.startswith("toml") else "train.json")
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "run"
    data = [] if "synthetic" in case else ["--data", "synthetic:2:16x16"]
    r = idol_here("train", "--config", path, *data, "-o", out)
    assert_one_line_error(r, *words)
    assert not out.exists()


def test_config_that_is_a_folder_or_missing(tmp_path):
    for path, words in ((tmp_path, ["not a file"]), (tmp_path / "none.json", ["none.json"])):
        assert_one_line_error(idol_here("train", "--config", path, "-o", tmp_path / "run"), *words)
    assert not (tmp_path / "run").exists()


def _train_main(*args) -> subprocess.CompletedProcess:
    """`python -m idol_core.train ARGS` in this process."""
    from idol_core.train.__main__ import main

    return run_main_here(main, args)


@pytest.mark.parametrize("argv", [["--threads", "-1", *T], [*T, "--threads", "99999"], [*E, "--threads", "x"]],
                         ids=["threads-negative", "threads-huge", "threads-text"])
def test_threads_of_the_training_module(argv, tmp_path):
    out = tmp_path / "run"
    assert_one_line_error(_train_main(*_fill(argv, out)), "--threads")
    assert not out.exists()


def test_training_arguments_through_a_real_process(tmp_path):
    """The same check in a real interpreter, `python -m idol_core.train` (`idol train` is the
    same code in idol_core.cli, whose real-process exits test_hostile_inputs / _outputs check)."""
    out = tmp_path / "run"
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"base": "tiny_cpu", "optim": {"batch_size": 0}}))
    assert_one_line_error(idol("--threads", "0", "train", "--config", cfg, "-o", out, module="idol_core.train"),
                          "optim.batch_size")
    assert not out.exists()


def test_valid_training_values_still_parse(tmp_path):
    """The edges of each range are accepted (the config is built; nothing is trained)."""
    import argparse

    from idol_core.cli import build_parser
    from idol_core.train.cli_train import config_from_args
    from idol_core.train.cli_finetune import finetune_config

    p = build_parser()
    a = p.parse_args(_fill(T + ["--max-steps", "10000000", "--stop-at", "1", "--set", "optim.lr=1",
                                "--set", "optim.batch_size=256", "--set", "optim.betas=[0, 0.999]", "--device", "cpu"],
                           tmp_path / "run"))
    cfg = config_from_args(a)
    assert (cfg.optim.max_steps, cfg.optim.lr, cfg.optim.batch_size) == (10_000_000, 1.0, 256)
    a = p.parse_args(_fill(F + ["--steps", "1", "--lr", "1e-9"], tmp_path / "run"))
    assert finetune_config(a).optim.max_steps == 1
    a = p.parse_args(_fill(E + ["--views", "0,3,1023", "--refine-steps", "100000", "--seed", "4294967295"],
                           tmp_path / "run"))
    assert a.views == [0, 3, 1023] and isinstance(a, argparse.Namespace)
    assert p.parse_args(_fill(E, tmp_path / "run")).views is None
