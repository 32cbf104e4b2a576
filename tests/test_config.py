"""Configuration: validated once into frozen objects; every mistake is one line naming file and key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from conftest import S3, S4, assert_one_line_error, cli

from tdc_hil.config.experiment import ConfigError, Experiment, TdcivfConfig
from tdc_hil.config.files import load_drive_file, load_experiment
from tdc_hil.config.paths import apply_overrides, parse_override
from tdc_hil.laws.tdc import impedance_gains


def test_paper_files_load_with_the_chapter_numbers() -> None:
    s3 = load_experiment(S3)
    p = s3.plant
    assert (p.mass, p.length, p.inertia, p.spring, p.gravity, p.viscous, p.coulomb) == (
        8.163, 0.35, 1.0, 10.0, 9.8, 10.0, 20.0)
    assert impedance_gains(s3.controllers.ifbic, 1) == (1.0, 20.0, 100.0)
    assert s3.experiment.rate_hz == 1000 and s3.experiment.duration == 10.0
    s4 = load_experiment(S4)
    assert s4.controllers.pid.k == 1000 and s4.controllers.pid.td == 0.05 and s4.controllers.pid.ti == 0.2
    assert s4.controllers.afc.eta == 0.001 and s4.controllers.afc.alpha == 0.7
    t = s4.controllers.tdcivf
    assert (t.mbar, t.gamma) == (0.1, 50.0)
    assert impedance_gains(t, 1) == (1.0, 20.0, 100.0)  # omega_d = 10, zeta = 1 -> K_V = 20, K_P = 100 (eq. 43)
    assert s4.trajectory.points == (0.0, 0.1, -0.1, 0.1, -0.1, 0.1, -0.1, 0.0, 0.0)
    assert s4.trajectory.segment_duration * 8 == 6.0


def test_configs_are_frozen() -> None:
    exp = load_experiment(S4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        exp.plant.coulomb = 1.0  # type: ignore[misc]


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "exp.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, where", [
    ("plant:\n  inertia: 0\n", "plant.inertia: must be > 0"),
    ("plant:\n  inertia: -1.0\n", "plant.inertia"),
    ("plant:\n  coulomb: -2\n", "plant.coulomb: must be >= 0"),
    ("plant:\n  viscous: -0.1\n", "plant.viscous"),
    ("plant:\n  inertai: 1\n", "plant.inertai: unknown key"),
    ("plant:\n  mass: heavy\n", "plant.mass: must be a number, got a string"),
    ("experiment:\n  rate_hz: 0\n", "experiment.rate_hz: must be > 0"),
    ("controllers:\n  tdcivf: {mbar: 0, gamma: 1, omega_d: 10, zeta: 1}\n", "controllers.tdcivf.mbar"),
    ("controllers:\n  tdcivf: {mbar: 0.1, gamma: 1}\n", "controllers.tdcivf: the target impedance needs"),
    ("controllers:\n  tdcivf: {mbar: 0.1, gamma: 1, omega_d: 10, zeta: 1, md: 1}\n", "either md/bd/kd or omega_d/zeta"),
    ("trajectory:\n  kind: spiral\n", "trajectory.kind: must be one of"),
    ("drive:\n  position_limits: [1, -1]\n", "drive: position_limits"),
    ("drive:\n  watchdog_periods: 2.5\n", "drive.watchdog_periods: must be an integer"),
    ("plant:\n  coulomb: 20\n  stiction: 10\n", "stiction (10.0) must be >= coulomb"),
    ("plant: [1, 2]\n", "plant: must be a mapping, got a list"),
    ("experiment:\n  task: fly\n", "experiment.task: must be one of 'motion', 'impedance'"),
    ("plant:\n  wall: {stiffness: -1}\n", "plant.wall.stiffness"),
])
def test_invalid_values_name_file_and_key(tmp_path: Path, text: str, where: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_experiment(p)
    msg = str(err.value)
    assert str(p) in msg and where in msg, msg
    assert "\n" not in msg


def test_malformed_yaml_and_missing_file(tmp_path: Path) -> None:
    p = _write(tmp_path, "plant:\n  inertia: [1\n")
    with pytest.raises(ConfigError, match=r"malformed YAML at line \d+"):
        load_experiment(p)
    with pytest.raises(ConfigError, match="no such file"):
        load_experiment(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_experiment(_write(tmp_path, "- 1\n- 2\n"))


def test_yaml_is_loaded_with_the_safe_loader(tmp_path: Path) -> None:
    p = _write(tmp_path, "plant: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_experiment(p)


def test_overrides_by_dotted_path() -> None:
    exp = load_experiment(S3, ["plant.coulomb=5", "plant.viscous=0", "controller.gamma=80", "controller.mbar=0.2"],
                          ("tdcivf",))
    assert exp.plant.coulomb == 5.0 and exp.plant.viscous == 0.0
    assert exp.controllers.tdcivf.gamma == 80.0 and exp.controllers.tdcivf.mbar == 0.2
    assert exp.controllers.ifbic.mbar == 0.1  # not selected: untouched
    both = load_experiment(S3, ["controller.mbar=0.3"], ("ifbic", "tdcivf"))
    assert both.controllers.ifbic.mbar == 0.3 and both.controllers.tdcivf.mbar == 0.3
    wall = load_experiment(S3, ["plant.wall.position=0.1"])
    assert wall.plant.wall is not None and wall.plant.wall.position == 0.1 and wall.plant.wall.stiffness == 12000


@pytest.mark.parametrize("override, message", [
    ("plant.colomb=5", "no such setting (plant.colomb does not exist)"),
    ("nothing=1", "nothing does not exist"),
    ("controller.gama=1", "no selected controller"),
    ("plant.coulomb", "expected KEY=VALUE"),
    ("plant.coulomb=-1", "plant.coulomb: must be >= 0"),
    ("plant.coulomb=abc", "must be a number"),
])
def test_bad_overrides(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_experiment(S3, [override], ("tdcivf",))
    assert message in str(err.value)


def test_gamma_only_goes_to_laws_that_have_it() -> None:
    with pytest.raises(ConfigError, match="no selected controller"):
        load_experiment(S4, ["controller.gamma=10"], ("pid",))
    assert parse_override("a.b=[1, 2]") == ("a.b", [1, 2])
    assert apply_overrides({}, [("plant.coulomb", 3)]) == {"plant": {"coulomb": 3}}


def test_drive_file_accepts_an_experiment_or_a_plant_file() -> None:
    from conftest import ROOT

    a = load_drive_file(S4)
    b = load_drive_file(ROOT / "configs" / "plants" / "paper_arm.yaml")
    assert a.plant == b.plant


def test_default_experiment_is_the_chapter_arm() -> None:
    exp = Experiment()
    assert exp.plant.inertia == 1.0 and exp.plant.coulomb == 20.0
    assert isinstance(TdcivfConfig(omega_d=10, zeta=1), TdcivfConfig)


@pytest.mark.parametrize("args, fragment", [
    (["run", "--experiment", "no/such.yaml"], "no/such.yaml: no such file"),
    (["run", "--set", "plant.nope=1"], "plant.nope does not exist"),
    (["run", "--set", "plant.inertia=0"], "plant.inertia: must be > 0"),
    (["run", "--controller", "lqr"], "unknown controller 'lqr'"),
    (["run", "--bus", "nosuchiface:chan"], "unknown python-can interface"),
    (["run", "--bus", "vcan99", "-c", "pid"], "vcan99"),
    (["run", "--frobnicate"], "unrecognized arguments"),
])
def test_cli_user_errors_are_one_line_exit_2(args: list[str], fragment: str) -> None:
    line = assert_one_line_error(cli(*args))
    assert fragment in line, line


def test_cli_bad_yaml_types(tmp_path: Path) -> None:
    p = _write(tmp_path, "experiment:\n  duration: '10 s'\n")
    line = assert_one_line_error(cli("run", "--experiment", str(p)))
    assert "experiment.duration: must be a number" in line
