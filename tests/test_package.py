"""The package as people install it: a built wheel in a fresh environment, run from a folder
outside the repository, flies a shipped scenario by its name on the shipped aircraft data;
shipped scenarios are listed and found by name; one version (the root's contents: test_layout.py)."""
import json
import os
import subprocess
import sys
import sysconfig
from importlib.metadata import version
from pathlib import Path

import pytest

from conftest import ROOT, assert_one_line_error, harness


def test_one_version_for_the_package_the_command_and_the_metadata():
    import harness as h
    r = harness("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"harness {h.__version__}"
    assert version("flightnav-harness") == h.__version__


def test_every_shipped_scenario_is_listed_with_its_description_and_found_by_name(tmp_path):
    r = harness("scenarios", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    listed = {line.split()[0]: line.split(None, 1)[1] for line in r.stdout.splitlines()[:-2]}
    files = {p.relative_to(ROOT / "scenarios").with_suffix("").as_posix() for p in (ROOT / "scenarios").rglob("*.yaml")}
    assert set(listed) == files
    assert all(len(d) > 20 for d in listed.values())
    from harness import shipped
    assert shipped.find_scenario("circuit") == ROOT / "scenarios/circuit.yaml"
    assert shipped.find_scenario("outage-mems") == ROOT / "scenarios/paper/outage-mems.yaml"         # the stem
    assert shipped.find_scenario("paper-outage-mems") == ROOT / "scenarios/paper/outage-mems.yaml"   # the name key
    assert shipped.find_scenario("flight") == ROOT / "scenarios/paper/flight.yaml"
    r = harness("validate", "circuit", "sky/banked-s-turns", cwd=tmp_path)
    assert r.returncode == 0, r.stderr


def test_a_misspelt_scenario_name_is_one_line_with_the_closest_names(tmp_path):
    r = harness("run", "circuitt", cwd=tmp_path)
    assert_one_line_error(r, "circuitt", "did you mean circuit", "harness scenarios")


def _site_packages(prefix):
    return Path(sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)}))


@pytest.mark.slow
def test_the_built_wheel_flies_a_shipped_scenario_by_name_outside_the_repository(tmp_path):
    """Build the wheel, install it (without its dependencies, which come from this environment's
    site-packages through a .pth, never from the checkout) into a new virtual environment, and
    from a folder outside the repository run `harness run circuit`: it must fly the same flight,
    byte for byte, as the checkout does, which it can only do on aircraft/c172x's gains and the
    shipped circuit.yaml (with the defaults of aircraft.Gains the climb and the circuit differ)."""
    dist = tmp_path / "dist"
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "-w",
                        str(dist), str(ROOT)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    wheel, = dist.glob("flightnav_harness-*.whl")
    import zipfile
    names = set(zipfile.ZipFile(wheel).namelist())
    for p in (ROOT / "aircraft").rglob("harness.yaml"):
        assert f"harness/aircraft/{p.relative_to(ROOT / 'aircraft').as_posix()}" in names
    for p in (ROOT / "scenarios").rglob("*.yaml"):
        assert f"harness/scenarios/{p.relative_to(ROOT / 'scenarios').as_posix()}" in names
    for p in [*(ROOT / "aircraft").rglob("*.parm"), *(ROOT / "scenarios").rglob("*.parm")]:     # ArduPilot's files
        assert f"harness/{p.relative_to(ROOT).as_posix()}" in names, p
    assert "harness/ardupilot/sitl.py" in names

    env = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
    r = subprocess.run([str(env / "bin/python"), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
                        str(wheel)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    # JSBSim finds its aircraft and engines under its own environment's site-packages, so it is
    # installed there for real (this environment's version, from pip's cache or the registry),
    # before the other dependencies are put on the path
    r = subprocess.run([str(env / "bin/python"), "-m", "pip", "install", "--quiet", "--no-deps",
                        f"jsbsim=={version('jsbsim')}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    # the rest of the dependencies: this environment's, after them on the path
    here = Path(sysconfig.get_paths()["purelib"])
    (_site_packages(env) / "deps.pth").write_text(f"{here}\n")
    away = tmp_path / "elsewhere"
    away.mkdir()
    clean = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(env / "bin/python"), "-c", "import harness, harness.shipped as s; "
                            "print(harness.__file__); print(s.aircraft_dir()); print(s.scenarios_dir())"],
                           cwd=away, capture_output=True, text=True, env=clean, check=True).stdout.split()
    assert all(Path(w).is_relative_to(env) for w in where), where

    # both runs without numba's compilation (a new environment would compile every kernel, a
    # minute and more, for what the rest of the suite tests compiled): the flight is the same
    args = ["run", "circuit", "--duration", "60", "--no-plots", "--quiet"]
    plain = dict(clean, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([str(env / "bin/harness"), *args, "--out", "out"], cwd=away, capture_output=True, text=True,
                       env=plain, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    ours = subprocess.run([sys.executable, "-m", "harness", *args, "--out", str(tmp_path / "checkout")], cwd=ROOT,
                          capture_output=True, text=True, env=plain, timeout=900)
    assert ours.returncode == 0, ours.stderr
    assert (away / "out/truth.csv").read_bytes() == (tmp_path / "checkout/truth.csv").read_bytes()
    s = json.loads((away / "out/summary.json").read_text())
    assert s["scenario"] == "circuit" and not s["warnings"]
    # AND ArduPilot's scenario, without the binary, says what to set (and with the stand-in's, would fly:
    # test_ardupilot.py)
    r = subprocess.run([str(env / "bin/harness"), "validate", "ardupilot-circuit"], cwd=away, capture_output=True,
                       text=True, env={k: v for k, v in plain.items() if k != "HARNESS_ARDUPILOT"}, timeout=300)
    assert r.returncode == 2 and "HARNESS_ARDUPILOT" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    # and aircraft/c172x is not the defaults (its circuit speed and flare height are its own)
    from harness.truth import aircraft
    info = aircraft.find("c172x", _jsbsim_root())
    assert info.ground != aircraft.GroundParams() and info.ground.circuit_kts == 85


def _jsbsim_root():
    import jsbsim
    return jsbsim.get_default_root_dir()
