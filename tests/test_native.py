"""The compiled hot path (tdc_hil.host.native): loaded whole or not at all, never stale, the same bits.

`make test` builds it first (`make native`), so this suite runs against the compiled modules where a C
compiler exists; the tests here check that it did, that a stale or foreign build falls back to the
source as a whole, and that the source and the compiled group give every logged number to the bit.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tdc_hil.host import native
from tdc_hil.laws.base import ControlLaw, Measurement
from tdc_hil.laws.trajectories import Hold

ROOT = Path(__file__).resolve().parents[1]
ENV_AT_START = os.environ.get("TDC_HIL_NATIVE")
sys.path.insert(0, str(ROOT / "scripts"))
import build_native  # noqa: E402

NO_COMPILER = build_native.compiler_missing()


def python(code: str, mode: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, TDC_HIL_NATIVE=mode)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=env,
                          timeout=600)


# ------------------------------------------------------------------ the build of this checkout
@pytest.mark.skipif(NO_COMPILER is not None, reason=f"{NO_COMPILER}: the hot path is pure Python here")
def test_this_checkout_runs_compiled_every_module_of_the_group() -> None:
    """Where a compiler exists `make` built the group, and a process that imports it gets every module
    from its extension (run `make native` if this fails after an edit)."""
    binaries, reason = native.check()
    assert binaries is not None, reason
    code = ("import importlib, json; from tdc_hil.host import native as n; "
            "[importlib.import_module(m) for m in n.MODULES]; "
            "print(json.dumps([n.status().describe(), n.loaded_compiled()]))")
    described, compiled = json.loads(python(code, "auto").stdout)
    assert described == f"compiled (mypyc, {len(native.MODULES)} modules)"
    assert compiled == list(native.MODULES)
    assert native.status().compiled and native.loaded_compiled() == [m for m in native.MODULES if m in sys.modules]


def test_tdc_hil_native_0_loads_every_module_from_source() -> None:
    code = ("import importlib, json; from tdc_hil.host import native as n; "
            "mods = [importlib.import_module(m) for m in n.MODULES]; "
            "print(json.dumps([n.status().describe(), n.loaded_compiled(), [m.__file__ for m in mods]]))")
    described, compiled, files = json.loads(python(code, "0").stdout)
    assert described == "pure Python (TDC_HIL_NATIVE=0)" and compiled == []
    assert [Path(f).relative_to(ROOT) for f in files] == [native.source_path(m) for m in native.MODULES]


def test_a_bad_tdc_hil_native_is_one_line_and_status_2() -> None:
    p = python("import tdc_hil", "fast")
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        "tdc-hil: TDC_HIL_NATIVE='fast': use 0 (pure Python), 1 (compiled, or exit) or auto"]


def test_tdc_hil_native_1_without_a_loadable_build_exits_2_saying_why(monkeypatch: pytest.MonkeyPatch,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(native, "_status", None)
    monkeypatch.setattr(native, "_check", lambda root, build_dir: (
        None, "tdc_hil/laws/pid.py changed since the build: make native", {}))
    monkeypatch.setenv("TDC_HIL_NATIVE", "1")
    finders = list(sys.meta_path)
    with pytest.raises(SystemExit) as e:
        native.install()
    assert e.value.code == 2 and sys.meta_path == finders
    assert capsys.readouterr().err == ("tdc-hil: TDC_HIL_NATIVE=1 but the compiled hot path cannot load: "
                                       "tdc_hil/laws/pid.py changed since the build: make native\n")


def test_a_group_already_imported_from_source_is_not_mixed_with_extensions(monkeypatch: pytest.MonkeyPatch) -> None:
    """This process has imported (some of) the group already: a fresh build found now must not be
    put in front of it, or compiled and interpreted copies of one module would meet."""
    monkeypatch.setattr(native, "_status", None)
    monkeypatch.setattr(native, "_check", lambda root, build_dir: (
        {m: Path("/nonexistent.so") for m in native.MODULES}, "fresh", {}))
    monkeypatch.delenv("TDC_HIL_NATIVE", raising=False)
    finders = list(sys.meta_path)
    status = native.install()
    assert not status.compiled and sys.meta_path == finders
    assert status.reason.endswith("was imported from source before the compiled group")


def test_importing_the_build_script_leaves_the_environment_alone() -> None:
    """The suite imports scripts/build_native.py: it must not set TDC_HIL_NATIVE for the processes the
    later tests start (they run compiled, as the user's do)."""
    assert "TDC_HIL_NATIVE" not in os.environ or os.environ["TDC_HIL_NATIVE"] == ENV_AT_START


def test_without_a_c_compiler_make_native_says_so_and_builds_nothing(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(native, "check", lambda: (None, "not built: make native"))
    monkeypatch.setattr(build_native, "compiler_missing", lambda: "no C compiler (cc)")
    monkeypatch.setattr(build_native, "build", lambda jobs: pytest.fail("built without a compiler"))
    assert build_native.main([]) == 0
    assert capsys.readouterr().out == ("compiled hot path: no C compiler (cc); the hot path stays pure Python "
                                       "(about half the lockstep speed)\n")


def test_make_native_checks_before_it_builds(monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(build_native, "build", lambda jobs: pytest.fail("built a fresh build"))
    monkeypatch.setattr(native, "check", lambda: ({}, "fresh"))
    assert build_native.main(["--check"]) == 0 and build_native.main([]) == 0
    monkeypatch.setattr(native, "check", lambda: (None, "tdc_hil/wire/frames.py changed since the build: make native"))
    assert build_native.main(["--check"]) == 1
    assert capsys.readouterr().out.splitlines() == [
        "compiled hot path: fresh",
        f"compiled hot path: up to date ({len(native.MODULES)} modules in build/mypyc)",
        "compiled hot path: tdc_hil/wire/frames.py changed since the build: make native"]


# ------------------------------------------------------------------ a build that must not load
@pytest.fixture
def build(tmp_path: Path) -> tuple[Path, Path, dict[str, object]]:
    """A fake checkout and build: two sources, their extensions (empty files) and the manifest."""
    root, out = tmp_path / "root", tmp_path / "build"
    sources = {}
    for name in native.MODULES[:2]:
        src = root / native.source_path(name)
        src.parent.mkdir(parents=True, exist_ok=True)
        src.write_text(f"# {name}\n")
        sources[str(native.source_path(name))] = native.digest(src)
    binaries = {}
    for name in native.MODULES:
        rel = f"lib/{name.replace('.', '/')}{native.abi()}"
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(b"")
        binaries[name] = rel
    manifest = {"format": native.FORMAT, "abi": native.abi(), "modules": list(native.MODULES),
                "sources": sources, "binaries": binaries}
    (out / "manifest.json").write_text(json.dumps(manifest))
    return root, out, manifest


def rewrite(out: Path, manifest: dict[str, object], **changes: object) -> None:
    (out / "manifest.json").write_text(json.dumps({**manifest, **changes}))


def test_a_fresh_build_is_found_with_every_extension(build: tuple[Path, Path, dict[str, object]]) -> None:
    root, out, _ = build
    binaries, reason = native.check(root, out)
    assert reason == "fresh" and binaries is not None and set(binaries) == set(native.MODULES)
    assert all(f.is_file() and f.is_relative_to(out) for f in binaries.values())


def test_an_edited_source_makes_the_whole_build_stale(build: tuple[Path, Path, dict[str, object]]) -> None:
    root, out, _ = build
    edited = root / native.source_path(native.MODULES[1])
    edited.write_text(edited.read_text() + "x = 1\n")
    assert native.check(root, out) == (None, f"{native.source_path(native.MODULES[1])} changed since the build: "
                                             "make native")
    edited.unlink()
    assert native.check(root, out) == (None, f"{native.source_path(native.MODULES[1])} is gone since the build: "
                                             "make native")


def test_a_build_of_another_interpreter_list_or_format_does_not_load(
        build: tuple[Path, Path, dict[str, object]]) -> None:
    root, out, manifest = build
    rewrite(out, manifest, abi=".cpython-312-x86_64-linux-gnu.so")
    assert native.check(root, out) == (None, f"built for .cpython-312-x86_64-linux-gnu.so, this interpreter is "
                                             f"{native.abi()}: make native")
    rewrite(out, manifest, modules=list(native.MODULES[:-1]))
    assert native.check(root, out) == (None, "the list of compiled modules changed since the build: make native")
    rewrite(out, manifest, format=native.FORMAT + 1)
    assert native.check(root, out) == (None, "the build is of another format: make native")
    (out / "manifest.json").write_text("{")
    assert native.check(root, out)[1].startswith(f"{out / 'manifest.json'} unreadable: ")
    (out / "manifest.json").unlink()
    assert native.check(root, out) == (None, "not built: make native")


def test_a_build_that_lost_an_extension_does_not_load(build: tuple[Path, Path, dict[str, object]]) -> None:
    root, out, manifest = build
    binaries = dict(manifest["binaries"])  # type: ignore[call-overload]
    (out / binaries[native.MODULES[3]]).unlink()
    assert native.check(root, out) == (None, f"the extension of {native.MODULES[3]} is gone: make native")
    del binaries[native.MODULES[3]]
    rewrite(out, manifest, binaries=binaries)
    assert native.check(root, out) == (None, "the build lacks some modules: make native")


def test_the_build_hashes_the_group_and_what_it_imports_of_ours() -> None:
    files = set(build_native.sources())
    assert {str(native.source_path(m)) for m in native.MODULES} <= files
    # what the group takes types and constants from (the config's dataclasses, the frame map's users)
    assert {"tdc_hil/config/experiment.py", "tdc_hil/errors.py", "tdc_hil/laws/kinematics.py",
            "firmware_sim/friction.py"} <= files
    assert "tdc_hil/cli.py" not in files and "tdc_hil/study/sweep.py" not in files


# ------------------------------------------------------------------ the same numbers, both ways
RUNS = """
import glob, hashlib, json, sys, tempfile
import tdc_hil
from tdc_hil.host import native
out = {"hot_path": native.status().describe()}
cases = [("paper_s4.yaml", "pid,afc,tdcivf", ["experiment.duration=2"]),
         ("paper_s3.yaml", "ifbic", ["experiment.duration=1"]),
         ("lugre_compensation.yaml", "", ["experiment.duration=1"]),
         ("links2.yaml", "", ["experiment.duration=1"])]
for name, controllers, overrides in cases:
    with tempfile.TemporaryDirectory() as d:
        runs = tdc_hil.run("configs/experiments/" + name, controllers, out=d, overrides=overrides)
        for r in runs.results:
            log = tdc_hil.open_log(r.mcap)
            t = log.ticks
            h = hashlib.sha256()
            for f in t.dtype.names:
                if f not in ("lateness", "rtt"):       # wall-clock figures
                    h.update(f.encode()); h.update(t[f].tobytes())
            fr = log.frames
            h.update(fr["id"].tobytes()); h.update(fr["data"].tobytes())
            out[name + ":" + r.controller] = [len(t), h.hexdigest(), r.tracking.max.hex()]
print(json.dumps(out))
"""


@pytest.mark.skipif(NO_COMPILER is not None, reason=f"{NO_COMPILER}: nothing compiled to compare with")
def test_compiled_and_source_log_every_number_to_the_bit() -> None:
    """The chapter's runs (PID, AFC, TDCIVF, IFBIC), the LuGre compensator and two links, in two
    processes, one from the extensions and one from the source: every logged tick field (but the
    wall-clock lateness and rtt) and every frame's bytes hash the same."""
    compiled = python(RUNS, "1")
    source = python(RUNS, "0")
    assert compiled.returncode == 0 and source.returncode == 0, (compiled.stderr[-2000:], source.stderr[-2000:])
    a, b = json.loads(compiled.stdout), json.loads(source.stdout)
    assert a.pop("hot_path").startswith("compiled") and b.pop("hot_path") == "pure Python (TDC_HIL_NATIVE=0)"
    assert sorted(a) == sorted(["paper_s4.yaml:pid", "paper_s4.yaml:afc", "paper_s4.yaml:tdcivf", "paper_s3.yaml:ifbic",
                                "lugre_compensation.yaml:lugre", "lugre_compensation.yaml:pid",
                                "lugre_compensation.yaml:tdcivf", "links2.yaml:pid", "links2.yaml:afc",
                                "links2.yaml:tdcivf"]), sorted(a)
    assert all(n > 500 for n, _, _ in a.values())
    assert a == b


def test_the_recorded_numbers_hold_from_the_source_too() -> None:
    """The suite runs compiled; the recorded-number tests run here once more from the source."""
    env = dict(os.environ, TDC_HIL_NATIVE="0")
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "tests/test_robustness.py::test_the_section_4_numbers_are_unchanged_to_the_bit",
                        "tests/test_njoint_laws.py", "tests/test_loop.py::test_a_run_past_the_seq_wrap_runs_on"],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=900)
    assert p.returncode == 0, p.stdout[-3000:]
    assert " passed" in p.stdout and "failed" not in p.stdout


# ------------------------------------------------------------------ what a user may still do
class Gain(ControlLaw):
    """An interpreted law on the compiled base: a user's own (u = 0.25 e, counting its steps)."""

    name = "gain"
    term_names = ("steps",)

    def _reset_terms(self) -> None:
        self.steps = 0.0

    def _torque(self) -> float:
        self.steps += 1.0
        return 0.25 * float(self.error)


def test_a_law_of_your_own_subclasses_the_compiled_base() -> None:
    law = Gain(0.001, Hold(0.1), command_limit=0.02)
    assert law.step(Measurement(t=0.0, position=0.04)) == 0.25 * (0.1 - 0.04)
    assert law.step(Measurement(t=0.001, position=-0.1)) == 0.02      # the base's clamp
    assert law.terms() == (2.0,) and type(law).__mro__[1] is ControlLaw


@pytest.mark.skipif(NO_COMPILER is not None or shutil.which("readelf") is None,
                    reason=f"{NO_COMPILER or 'no readelf'}: no compiled code to read")
def test_the_c_compiler_was_told_not_to_fuse_a_multiply_and_an_add() -> None:
    """The compiler's own record in the build (DWARF's DW_AT_producer, read by binutils' readelf):
    every unit was compiled with -ffp-contract=off, so no a*b+c is rounded once instead of twice."""
    binaries, reason = native.check()
    assert binaries is not None, reason
    for name, file in binaries.items():
        out = subprocess.run(["readelf", "--debug-dump=info", str(file)], capture_output=True, text=True,
                             check=True).stdout
        producers = [line for line in out.splitlines() if "DW_AT_producer" in line]
        assert producers and all("-ffp-contract=off" in p for p in producers), (name, producers[:1])
