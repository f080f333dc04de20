"""The pipeline runner: skip finished stages, continue interrupted ones, rerun what depends on a change."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from depthseg.cli import resolved_config
from depthseg.pipeline.stages import Pipeline, Stage, StageFailedError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def no_configs(argv):  # the fake commands below read no config file
    return None


def configs(argv):  # the CLI's resolver for the real training commands, none for the fake others
    return resolved_config(argv) if argv[0].startswith("train-") else None


def _stages(tmp_path, first_arg="a"):
    return [
        Stage("make", ("make", first_arg), outputs=(tmp_path / "made",)),
        Stage("train", ("train",), outputs=(tmp_path / "trained",), after=("make",), training=True,
              continues=True),
        Stage("report", ("report",), outputs=(tmp_path / "report",), after=("train",)),
    ]


class FakeRunner:
    def __init__(self, tmp_path, fail_on=None, status=130):
        self.calls, self.tmp_path, self.fail_on, self.status = [], tmp_path, fail_on, status

    def __call__(self, stage, argv):
        self.calls.append(argv)
        if stage.name == self.fail_on:
            (self.tmp_path / "trained").mkdir(exist_ok=True)
            (self.tmp_path / "trained" / "half.pt").write_text("x")
            return self.status
        for out in stage.outputs:
            out.mkdir(exist_ok=True)
        return 0


def test_rerun_skips_done_stages_and_a_training_continues_where_it_stopped(tmp_path, capsys):
    state = tmp_path / "stages"
    runner = FakeRunner(tmp_path, fail_on="train")
    with pytest.raises(StageFailedError, match="train .* was interrupted; run the same command again"):
        Pipeline(_stages(tmp_path), state, "demo", no_configs).run(runner)
    assert runner.calls == [["make", "a"], ["train", "--resume", "auto"]]

    again = FakeRunner(tmp_path)
    pipe = Pipeline(_stages(tmp_path), state, "demo", no_configs)
    assert [a for _, a in pipe.plan()] == ["skip", "continue", "run"]
    results = pipe.run(again)
    assert again.calls == [["train", "--resume", "auto"], ["report"]]
    assert (tmp_path / "trained" / "half.pt").exists()  # a continued training keeps its checkpoints
    assert [r.skipped for r in results] == [True, False, False]
    assert "done earlier" in capsys.readouterr().out

    third = FakeRunner(tmp_path)
    Pipeline(_stages(tmp_path), state, "demo", no_configs).run(third)
    assert third.calls == []


def test_a_changed_command_reruns_it_and_everything_that_reads_from_it(tmp_path):
    state = tmp_path / "stages"
    Pipeline(_stages(tmp_path), state, "demo", no_configs).run(FakeRunner(tmp_path))
    (tmp_path / "trained" / "old.pt").write_text("stale")
    changed = Pipeline(_stages(tmp_path, first_arg="b"), state, "demo", no_configs)
    assert [a for _, a in changed.plan()] == ["run", "run", "run"]
    runner = FakeRunner(tmp_path)
    changed.run(runner)
    assert len(runner.calls) == 3
    assert not (tmp_path / "trained" / "old.pt").exists()  # outputs of changed inputs are removed first


def test_an_interrupted_stage_that_cannot_continue_starts_clean(tmp_path):
    state = tmp_path / "stages"
    stages = _stages(tmp_path)
    with pytest.raises(StageFailedError, match="failed with exit status 2"):
        Pipeline(stages, state, "demo", no_configs).run(FakeRunner(tmp_path, fail_on="make", status=2))
    (tmp_path / "made").mkdir()
    (tmp_path / "made" / "partial").write_text("x")
    pipe = Pipeline(stages, state, "demo", no_configs)
    assert pipe.plan()[0][1] == "run"
    pipe.run(FakeRunner(tmp_path))
    assert not (tmp_path / "made" / "partial").exists()


def test_stages_must_read_only_from_earlier_ones(tmp_path):
    with pytest.raises(ValueError, match="do not come before it"):
        Pipeline([Stage("b", ("b",), after=("a",)), Stage("a", ("a",))], tmp_path, "x", no_configs)


def _toy(tmp_path: Path, config: Path, *extra: str) -> Stage:
    return Stage("train", ("train-toy", "--config", str(config), f"train.output_dir={tmp_path / 'trained'}", *extra),
                 outputs=(tmp_path / "trained",), training=True)


def test_a_changed_config_file_or_code_reruns_the_stage(tmp_path):
    state = tmp_path / "stages"
    config = tmp_path / "toy.yaml"
    shutil.copyfile(CONFIGS / "toy.yaml", config)
    stages = [_toy(tmp_path, config), Stage("report", ("report",), outputs=(tmp_path / "report",), after=("train",))]

    def plan(salt="code-1", stages=stages):
        return [a for _, a in Pipeline(stages, state, "demo", configs, salt=salt).plan()]

    Pipeline(stages, state, "demo", configs, salt="code-1").run(FakeRunner(tmp_path))
    assert plan() == ["skip", "skip"]
    config.write_text(config.read_text() + "# a comment changes no setting\n")
    assert plan() == ["skip", "skip"]  # the key is the resolved config, not the file's bytes
    config.write_text(config.read_text().replace("lr: 0.05", "lr: 0.01"))  # same command line, another setting
    assert plan() == ["run", "run"]
    Pipeline(stages, state, "demo", configs, salt="code-1").run(FakeRunner(tmp_path))
    assert plan(stages=[_toy(tmp_path, config, "train.lr=0.02"), stages[1]]) == ["run", "run"]  # an override
    assert plan(salt="code-2") == ["run", "run"]


def test_a_changed_base_file_reruns_every_stage_that_inherits_it(tmp_path):
    # adapnet_depth_synth.yaml names `base: adapnet_rgb_synth.yaml`: an edit of the base changes the depth
    # expert's settings too, though its own file and command line are unchanged
    for name in ("adapnet_rgb_synth.yaml", "adapnet_depth_synth.yaml"):
        shutil.copyfile(CONFIGS / name, tmp_path / name)
    assert "base: adapnet_rgb_synth.yaml" in (tmp_path / "adapnet_depth_synth.yaml").read_text()
    state = tmp_path / "stages"

    def stage(name: str, config: str) -> Stage:
        return Stage(f"train-{name}", ("train-seg", "--config", str(tmp_path / config),
                                       f"train.output_dir={tmp_path / name}"), outputs=(tmp_path / name,),
                     training=True, continues=True)

    stages = [stage("rgb", "adapnet_rgb_synth.yaml"), stage("depth", "adapnet_depth_synth.yaml"),
              Stage("evaluate", ("evaluate",), after=("train-depth",))]
    Pipeline(stages, state, "demo", configs, salt="c").run(FakeRunner(tmp_path))
    assert [a for _, a in Pipeline(stages, state, "demo", configs, salt="c").plan()] == ["skip"] * 3
    base = tmp_path / "adapnet_rgb_synth.yaml"
    text = base.read_text()
    assert "  lr: 0.002\n" in text
    base.write_text(text.replace("  lr: 0.002\n", "  lr: 0.004\n"))
    assert [a for _, a in Pipeline(stages, state, "demo", configs, salt="c").plan()] == ["run"] * 3


def test_a_bad_config_is_refused_before_any_stage_runs(tmp_path):
    from depthseg.errors import DepthsegError

    config = tmp_path / "toy.yaml"
    config.write_text((CONFIGS / "toy.yaml").read_text().replace("lr: 0.05", "lr: fast"))
    with pytest.raises(DepthsegError, match=f"{config}: train.lr: expected float"):
        Pipeline([_toy(tmp_path, config)], tmp_path / "stages", "demo", resolved_config)


@pytest.mark.slow
def test_a_training_stage_runs_in_its_own_process(tmp_path):
    # one training's process-wide settings must not reach the stages after it: train.deterministic switches
    # torch.use_deterministic_algorithms on for the whole process it trains in
    import os

    import torch

    from depthseg.cli.runners import run_in_process, stage_runner
    from depthseg.engine.logs import read_run_json

    def stage(out: str) -> Stage:
        return Stage(f"train-{out}", ("train-toy", "--config", str(CONFIGS / "toy.yaml"), "train.steps=2",
                                      "train.deterministic=true", "train.device=cpu", "train.val_every=0",
                                      "train.monitor=", "train.progress=false", "train.tensorboard=false",
                                      f"train.output_dir={tmp_path / out}"), outputs=(tmp_path / out,),
                     training=True)

    assert not torch.are_deterministic_algorithms_enabled()
    try:
        Pipeline([stage("in_process")], tmp_path / "a", "demo", resolved_config).run(run_in_process)
        assert torch.are_deterministic_algorithms_enabled()  # what an in-process training leaves behind
    finally:
        torch.use_deterministic_algorithms(False)
    assert read_run_json(tmp_path / "in_process")["pid"] == os.getpid()
    Pipeline([stage("child")], tmp_path / "b", "demo", resolved_config).run(stage_runner())
    assert read_run_json(tmp_path / "child")["status"] == "completed"
    assert read_run_json(tmp_path / "child")["pid"] != os.getpid()  # the pipeline's runner: its own process
    assert not torch.are_deterministic_algorithms_enabled()


def test_code_fingerprint_changes_with_any_source_file(tmp_path):
    from depthseg.pipeline.stages import PACKAGES, _package_roots, code_fingerprint

    assert set(_package_roots()) == set(PACKAGES)
    (tmp_path / "pkg" / "sub").mkdir(parents=True)
    (tmp_path / "pkg" / "a.py").write_text("x = 1\n")
    (tmp_path / "pkg" / "sub" / "b.py").write_text("y = 1\n")
    (tmp_path / "pkg" / "notes.txt").write_text("not code\n")
    roots = {"pkg": tmp_path / "pkg"}
    first = code_fingerprint(roots)
    (tmp_path / "pkg" / "notes.txt").write_text("changed\n")
    assert code_fingerprint(roots) == first
    (tmp_path / "pkg" / "sub" / "b.py").write_text("y = 2\n")
    assert code_fingerprint(roots) != first


def test_a_stage_process_gets_the_signals_this_process_gets(tmp_path):
    # SIGTERM to the pipeline (a scheduler, `timeout`) reaches the training in its child process once, so that it
    # can checkpoint and exit; the child's exit status is the stage's
    import os
    import signal
    import sys
    import threading
    import time

    from depthseg.cli.runners import run_child

    ready = tmp_path / "ready"
    child = ("import pathlib, signal, sys, time\n"
             "signal.signal(signal.SIGTERM, lambda *a: sys.exit(7))\n"
             f"pathlib.Path({str(ready)!r}).touch()\n"
             "time.sleep(60)\n")

    def terminate_when_ready():
        for _ in range(600):
            if ready.exists():
                break
            time.sleep(0.1)
        os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=terminate_when_ready, daemon=True).start()
    assert run_child([sys.executable, "-c", child]) == 7  # the child's own handler ran
    assert signal.getsignal(signal.SIGTERM) is before
    assert run_child([sys.executable, "-c", "import os, signal; os.kill(os.getpid(), signal.SIGKILL)"]) == 137
