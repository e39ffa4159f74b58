from pathlib import Path

import pytest

from conftest import ROOT, run_lopf
from lopf.config import LopfConfig, dump_config, load_config
from lopf.errors import ConfigError


def test_default_yaml_is_dump_config():
    assert (ROOT / "configs" / "default.yaml").read_text() == run_lopf("dump-config").stdout


def test_dump_then_load_round_trips(tmp_path: Path):
    cfg = load_config(overrides={"source": {"sensor": "vlp32c", "rate_hz": 20.0}})
    path = tmp_path / "cfg.yaml"
    path.write_text(dump_config(cfg))
    assert load_config(path) == cfg
    assert load_config(ROOT / "configs" / "default.yaml") == LopfConfig()


def test_the_outdoor_profile_changes_only_the_odometry():
    cfg = load_config(ROOT / "configs" / "outdoor.yaml")
    assert (cfg.odometry.mode, cfg.odometry.ground, cfg.odometry.deskew) == ("kiss_icp", "drop", False)
    default = LopfConfig()
    assert cfg.model_copy(update={"odometry": default.odometry}) == default


def test_override_file_changes_only_what_it_names(tmp_path: Path):
    path = tmp_path / "mine.yaml"
    path.write_text("source:\n  return_mode: last\n")
    cfg = load_config(path)
    assert cfg.source.return_mode == "last"
    assert cfg.source.sensor == LopfConfig().source.sensor
    assert cfg.viz == LopfConfig().viz


def test_unknown_key_names_key_and_file(tmp_path: Path):
    path = tmp_path / "typo.yaml"
    path.write_text("source:\n  sensr: vlp16\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert str(path) in str(err.value) and "source.sensr" in str(err.value)
    assert "allowed here: sensor" in str(err.value)
    path.write_text("sourse: {}\n")
    with pytest.raises(ConfigError, match="unknown key 'sourse'"):
        load_config(path)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("source:\n  rate_hz: -1\n", "source.rate_hz"),
        ("source:\n  sensor: hdl128\n", "unknown sensor 'hdl128'"),
        ("source: [1, 2\n", "not valid YAML"),
        ("- a\n- b\n", "must be a mapping"),
    ],
)
def test_invalid_values_are_clear(tmp_path: Path, text: str, needle: str):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle) as err:
        load_config(path)
    assert str(path) in str(err.value)


def test_cli_reports_config_error_in_one_line(tmp_path: Path):
    path = tmp_path / "typo.yaml"
    path.write_text("viz:\n  colour_by: ring\n")
    proc = run_lopf("dump-config", "--config", path, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "viz.colour_by" in proc.stderr
