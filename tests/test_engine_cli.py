"""The command line does not pay for PyTorch unless a command trains."""

from __future__ import annotations

import subprocess

from .engine_helpers import PYTHON, REPO, sub_env


def test_importing_the_command_line_does_not_import_torch() -> None:
    code = ("import sys, depthseg.cli, depthseg.engine, depthseg.engine.command\n"
            "parser = depthseg.cli.build_parser()\n"
            "parser.parse_args(['train-toy', '--config', 'configs/toy.yaml', 'train.steps=3'])\n"
            "print('torch' in sys.modules)")
    done = subprocess.run([PYTHON, "-c", code], env=sub_env(), cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_a_bad_override_is_blamed_on_the_override(capsys) -> None:
    from depthseg.cli import main

    assert main(["train-toy", "--config", str(REPO / "configs" / "toy.yaml"), "train.steps=abc"]) == 2
    err = capsys.readouterr().err
    assert err == "depthseg train-toy: error: override train.steps=abc: expected int, got str 'abc'\n", err


def test_overrides_may_follow_options_and_a_foreign_model_is_one_line(tmp_path, capsys) -> None:
    from depthseg.cli import main

    cfg = str(REPO / "configs" / "toy.yaml")
    run = f"train.output_dir={tmp_path / 'run'}"
    paused = main(["train-toy", "--config", cfg, "--stop-after", "2", run, "train.steps=4", "train.progress=false"])
    assert paused == 3  # not 0: `train && evaluate` must not evaluate an unfinished run
    assert (tmp_path / "run" / "checkpoints").is_dir()
    capsys.readouterr()
    assert main(["train-toy", "--config", cfg, "--resume", "auto", run, "train.steps=4", "toy.hidden=16",
                 "train.progress=false"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "its weights do not fit this model (size mismatch" in err
    assert "config differs: toy.hidden: 8 -> 16" in err
    try:
        main(["train-toy", "--config", cfg, "--stop-after", "2", "--no-such-flag"])
    except SystemExit as e:  # argparse's own usage error for anything that is not KEY=VALUE
        assert e.code == 2
    else:
        raise AssertionError("an unknown option was accepted")
    assert "unrecognized arguments: --no-such-flag" in capsys.readouterr().err


def test_only_rank_zero_reports_a_user_error(tmp_path, capsys, monkeypatch) -> None:
    from depthseg.cli import main

    args = ["match-raw", "--semantics", "x", "--raw", "y", "--mapping", str(tmp_path / "none.txt"), "--out",
            str(tmp_path / "o")]
    monkeypatch.setenv("RANK", "1")
    assert main(args) == 2
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("RANK", "0")
    assert main(args) == 2
    assert "none.txt: mapping file not found" in capsys.readouterr().err
