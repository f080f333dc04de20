"""The pipeline runner: skip finished stages, continue interrupted ones, rerun what depends on a change."""

from __future__ import annotations

import pytest

from depthseg.pipeline.stages import Pipeline, Stage, StageFailedError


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
        Pipeline(_stages(tmp_path), state, "demo").run(runner)
    assert runner.calls == [["make", "a"], ["train", "--resume", "auto"]]

    again = FakeRunner(tmp_path)
    pipe = Pipeline(_stages(tmp_path), state, "demo")
    assert [a for _, a in pipe.plan()] == ["skip", "continue", "run"]
    results = pipe.run(again)
    assert again.calls == [["train", "--resume", "auto"], ["report"]]
    assert (tmp_path / "trained" / "half.pt").exists()  # a continued training keeps its checkpoints
    assert [r.skipped for r in results] == [True, False, False]
    assert "done earlier" in capsys.readouterr().out

    third = FakeRunner(tmp_path)
    Pipeline(_stages(tmp_path), state, "demo").run(third)
    assert third.calls == []


def test_a_changed_command_reruns_it_and_everything_that_reads_from_it(tmp_path):
    state = tmp_path / "stages"
    Pipeline(_stages(tmp_path), state, "demo").run(FakeRunner(tmp_path))
    (tmp_path / "trained" / "old.pt").write_text("stale")
    changed = Pipeline(_stages(tmp_path, first_arg="b"), state, "demo")
    assert [a for _, a in changed.plan()] == ["run", "run", "run"]
    runner = FakeRunner(tmp_path)
    changed.run(runner)
    assert len(runner.calls) == 3
    assert not (tmp_path / "trained" / "old.pt").exists()  # outputs of changed inputs are removed first


def test_an_interrupted_stage_that_cannot_continue_starts_clean(tmp_path):
    state = tmp_path / "stages"
    stages = _stages(tmp_path)
    with pytest.raises(StageFailedError, match="failed with exit status 2"):
        Pipeline(stages, state, "demo").run(FakeRunner(tmp_path, fail_on="make", status=2))
    (tmp_path / "made").mkdir()
    (tmp_path / "made" / "partial").write_text("x")
    pipe = Pipeline(stages, state, "demo")
    assert pipe.plan()[0][1] == "run"
    pipe.run(FakeRunner(tmp_path))
    assert not (tmp_path / "made" / "partial").exists()


def test_stages_must_read_only_from_earlier_ones(tmp_path):
    with pytest.raises(ValueError, match="do not come before it"):
        Pipeline([Stage("b", ("b",), after=("a",)), Stage("a", ("a",))], tmp_path, "x")


def test_a_changed_config_file_or_code_reruns_the_stage(tmp_path):
    state = tmp_path / "stages"
    config = tmp_path / "c.yaml"
    config.write_text("lr: 1\n")
    stages = [Stage("train", ("train", "--config", str(config)), outputs=(tmp_path / "trained",)),
              Stage("report", ("report",), outputs=(tmp_path / "report",), after=("train",))]
    Pipeline(stages, state, "demo", salt="code-1").run(FakeRunner(tmp_path))
    assert [a for _, a in Pipeline(stages, state, "demo", salt="code-1").plan()] == ["skip", "skip"]
    config.write_text("lr: 2\n")  # same command line, other contents
    assert [a for _, a in Pipeline(stages, state, "demo", salt="code-1").plan()] == ["run", "run"]
    Pipeline(stages, state, "demo", salt="code-1").run(FakeRunner(tmp_path))
    assert [a for _, a in Pipeline(stages, state, "demo", salt="code-2").plan()] == ["run", "run"]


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
