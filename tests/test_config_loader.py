"""Config loader: unknown keys, wrong types and bad overrides are errors naming the dotted key."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from depthseg.engine.config import ConfigError, TrainConfig, config_to_yaml, load_config
from depthseg.engine.toy import ToyConfig

REPO = Path(__file__).resolve().parent.parent
CONFIGS = sorted((REPO / "configs").glob("*.yaml"))
TOY_CONFIGS = [p for p in CONFIGS if p.name.startswith("toy")]


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    """A config file; unless it names a base itself, it takes every key it does not set from configs/toy.yaml
    (config files must be complete, with or without their base)."""
    p = tmp_path / name
    if "base:" not in text:
        text = f"base: {REPO / 'configs' / 'toy.yaml'}\n{text}"
    p.write_text(text)
    return p


def test_shipped_toy_configs_load_and_list_every_key() -> None:
    assert TOY_CONFIGS, "no toy config shipped in configs/"
    for path in TOY_CONFIGS:
        cfg = load_config(ToyConfig, path)
        import yaml

        data = yaml.safe_load(path.read_text())
        assert set(data["train"]) == {f.name for f in dataclasses.fields(TrainConfig)}, path  # complete file
        assert cfg.train.optimizer in ("sgd", "adam", "adamw")


def test_values_and_types(tmp_path: Path) -> None:
    cfg = load_config(ToyConfig, write(tmp_path, "train:\n  lr: 1e-3\n  steps: 7\n  betas: [0.8, 0.99]\n"
                                                 "  optimizer: adamw\ntoy:\n  norm: none\n"))
    assert cfg.train.lr == 1e-3 and isinstance(cfg.train.lr, float)  # YAML 1.1 reads 1e-3 as a string
    assert cfg.train.steps == 7 and cfg.train.betas == (0.8, 0.99) and cfg.train.optimizer == "adamw"
    assert cfg.toy.norm == "none" and cfg.toy.hidden == 8  # unspecified keys come from the base file
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.train.lr = 1.0  # type: ignore[misc]


@pytest.mark.parametrize(("text", "message"), [
    ("train:\n  lrr: 0.1\n", "train.lrr: unknown key"),
    ("trian:\n  lr: 0.1\n", "trian: unknown key"),
    ("train:\n  lr: abc\n", "train.lr: expected float, got str 'abc'"),
    ("train:\n  steps: 1.5\n", "train.steps: expected int, got float 1.5"),
    ("train:\n  steps: true\n", "train.steps: expected int, got bool True"),
    ("train:\n  sync_bn: 1\n", "train.sync_bn: expected bool, got int 1"),
    ("train:\n  optimizer: rmsprop\n", "train.optimizer: expected one of 'sgd', 'adam', 'adamw', got str 'rmsprop'"),
    ("train:\n  betas: [0.9]\n", "train.betas: expected a list of 2 items, got 1"),
    ("train:\n  betas: [0.9, x]\n", "train.betas[1]: expected float, got str 'x'"),
    ("train: 3\n", "train: expected a mapping"),
    ("train:\n  keep_last: 0\n", "train.keep_last: must be >= 1"),
    ("train:\n  schedule: step\n", "train.step_every: schedule 'step' needs"),
])
def test_file_errors_name_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")) as e:
        load_config(ToyConfig, write(tmp_path, text))
    assert str(tmp_path / "c.yaml") in str(e.value)


def test_overrides(tmp_path: Path) -> None:
    path = write(tmp_path, "train:\n  lr: 0.1\n")
    cfg = load_config(ToyConfig, path, ["train.lr=1e-3", "train.betas=[0.5, 0.6]", "toy.norm=none",
                                        "train.output_dir=runs/x", "train.amp=bf16"])
    assert (cfg.train.lr, cfg.train.betas, cfg.toy.norm, cfg.train.output_dir, cfg.train.amp) == \
        (1e-3, (0.5, 0.6), "none", "runs/x", "bf16")


@pytest.mark.parametrize(("override", "message"), [
    ("train.lrr=1", "override train.lrr: unknown key 'train.lrr'"),
    ("model.depth=3", "override model.depth: unknown key 'model'"),
    ("train.lr.x=1", "override train.lr.x: train.lr is not a section"),
    ("train.lr", "override 'train.lr': expected KEY=VALUE"),
    ("train.lr=abc", "override train.lr=abc: expected float, got str 'abc'"),
    ("train.steps=abc", "override train.steps=abc: expected int, got str 'abc'"),
    ("train.betas=[0.9, x]", "override train.betas=[0.9, x]: train.betas[1]: expected float, got str 'x'"),
    ("train.steps=-1", "override train.steps=-1: must be >= 0"),  # a check of the dataclass, after the types
    ("train.steps=[1", "override train.steps: value '[1' is not a YAML scalar"),
])
def test_bad_overrides_name_the_override_not_the_file(tmp_path: Path, override: str, message: str) -> None:
    path = write(tmp_path, "train:\n  lr: 0.1\n")
    with pytest.raises(ConfigError) as e:
        load_config(ToyConfig, path, ["train.lr=0.2", override])
    assert str(e.value).startswith(message), str(e.value)
    assert str(path) not in str(e.value) and "c.yaml" not in str(e.value)


def test_file_error_stays_the_files_with_overrides(tmp_path: Path) -> None:
    path = write(tmp_path, "train:\n  keep_last: 0\n")
    with pytest.raises(ConfigError, match="^" + re.escape(f"{path}: train.keep_last: must be >= 1")):
        load_config(ToyConfig, path, ["train.steps=3", "toy.hidden=4"])


def test_one_base_file(tmp_path: Path) -> None:
    full = (REPO / "configs" / "toy.yaml").read_text()
    (tmp_path / "base.yaml").write_text(full.replace("  lr: 0.05", "  lr: 0.1").replace("  hidden: 8", "  hidden: 3"))
    child = write(tmp_path, "base: base.yaml\ntrain:\n  steps: 9\n")
    cfg = load_config(ToyConfig, child)
    assert (cfg.train.lr, cfg.train.steps, cfg.toy.hidden) == (0.1, 9, 3)
    write(tmp_path, "base: base.yaml\n", "mid.yaml")
    with pytest.raises(ConfigError, match="may not name another base"):
        load_config(ToyConfig, write(tmp_path, "base: mid.yaml\n", "leaf.yaml"))
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(ToyConfig, write(tmp_path, "base: missing.yaml\n", "bad.yaml"))


def test_a_file_must_list_every_key(tmp_path: Path) -> None:
    partial = tmp_path / "partial.yaml"
    partial.write_text("train:\n  lr: 0.1\n")
    with pytest.raises(ConfigError, match=r"partial.yaml: missing key train.steps \(and \d+ more\); config files list"):
        load_config(ToyConfig, partial)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ConfigError, match="empty.yaml"):
        load_config(ToyConfig, empty)
    text = (REPO / "configs" / "toy.yaml").read_text()
    partial.write_text("\n".join(ln for ln in text.splitlines() if not ln.strip().startswith("momentum:")))
    with pytest.raises(ConfigError, match="missing key train.momentum; config files list every key"):
        load_config(ToyConfig, partial)


def test_resolved_yaml_round_trips(tmp_path: Path) -> None:
    cfg = load_config(ToyConfig, write(tmp_path, "train:\n  lr: 2.5e-4\n  betas: [0.8, 0.9]\n"), ["toy.dropout=0.25"])
    again = load_config(ToyConfig, write(tmp_path, config_to_yaml(cfg), "resolved.yaml"))
    assert again == cfg


def test_a_yaml_syntax_error_names_line_and_column(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("train:\n  lr: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: not valid YAML \(line 3, column 1: expected ','"):
        load_config(ToyConfig, bad)


def test_string_overrides_are_taken_as_written(tmp_path: Path) -> None:
    # YAML 1.1 would read "off" as False and 2024-01-01 as a date; a str field takes the text
    path = write(tmp_path, "")
    for text in ("off", "2024-01-01", "null", "1e3", "yes"):
        cfg = load_config(ToyConfig, path, [f"train.output_dir={text}"])
        assert cfg.train.output_dir == text
    cfg = load_config(ToyConfig, path, ["train.monitor=", "train.monitor_mode=min", "toy.norm=none"])
    assert (cfg.train.monitor, cfg.train.monitor_mode, cfg.toy.norm) == ("", "min", "none")
    with pytest.raises(ConfigError, match="override train.optimizer=off: expected one of 'sgd', 'adam', 'adamw', "
                                          "got str 'off'"):
        load_config(ToyConfig, path, ["train.optimizer=off"])
    cfg = load_config(ToyConfig, path, ["train.lr=1e-3", "train.sync_bn=true", "train.betas=[0.5, 0.6]"])
    assert (cfg.train.lr, cfg.train.sync_bn, cfg.train.betas) == (1e-3, True, (0.5, 0.6))  # others stay YAML
