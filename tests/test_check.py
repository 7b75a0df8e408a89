"""`harness check`: CI replay against golden summaries can pass, fail, and report failures."""
import json
import shutil

import pytest

from conftest import ROOT, harness, real_arduplane


@pytest.mark.slow
def test_shipped_scenarios_hold_and_a_perturbed_golden_fails(tmp_path):
    # GIVEN a copy of the committed golden folder
    gold = tmp_path / "golden"
    shutil.copytree(ROOT / "tests" / "golden", gold)
    # WHEN every shipped scenario is replayed (this is the CI replay of every flight script)
    p = harness("check", "scenarios", "--golden", str(gold), "--jobs", "2")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr
    n = len([f for f in (ROOT / "scenarios").rglob("*.yaml") if not f.name.startswith(".")])
    # (a scenario ArduPilot flies is skipped, named, where its binary is not set)
    skipped = "" if real_arduplane() else " (1 skipped: ardupilot-circuit)"
    assert f"all {n - bool(skipped)} scenarios hold{skipped}" in p.stdout, p.stdout[-500:]
    # AND no shipped scenario warns where its golden holds no warning (each would be a new figure; the
    # real drive did until its reference point and its RTK velocity lag were found)
    warned = {ln.split()[0] for ln in p.stdout.splitlines() if " warnings." in ln and "new figure" in ln}
    assert warned == set(), warned
    # AND the goldens that hold warnings are these, each warning its case's: the real logs' (the Thor
    # pitot's scale no state holds, ArduPilot's filtered IMU and missing EKF origin, the CubeOrange log's
    # dropped stretch), the partial blockage's over-confident updates as the sky closes (docs/sky.md) and
    # the ramp fault's updates, which its injected fault makes inconsistent (docs/integrity.md)
    holding = {f.stem for f in (ROOT / "tests" / "golden").glob("*.json")
               if any(k.startswith("warnings.") for k in json.loads(f.read_text())["figures"])}
    assert holding == {"umn-thor", "ardupilot-copter", "px4-cubeorange", "sky-partial-blockage", "sky-ramp-fault"}, holding
    # AND one figure is moved beyond its tolerance
    g = json.loads((gold / "default.json").read_text())
    fig = g["figures"]["errors.pos_rms_m.horiz"]
    fig["value"] = fig["value"] * (1 + 3 * fig["rel_tol"]) + 3 * fig["abs_tol"]
    (gold / "default.json").write_text(json.dumps(g))
    only = tmp_path / "scen"
    only.mkdir()
    shutil.copy(ROOT / "scenarios" / "default.yaml", only / "default.yaml")
    p = harness("check", str(only), "--golden", str(gold))
    # THEN the check fails naming the scenario and the figure
    assert p.returncode == 1
    bad = [line for line in p.stdout.splitlines() if "REGRESSION" in line]
    assert len(bad) == 1 and bad[0].startswith("default") and "errors.pos_rms_m.horiz" in bad[0], p.stdout
    # AND restored, it passes again
    shutil.copy(ROOT / "tests" / "golden" / "default.json", gold / "default.json")
    assert harness("check", str(only), "--golden", str(gold)).returncode == 0


def test_results_do_not_depend_on_jobs(tmp_path):
    for jobs in ("1", "2"):
        p = harness("check", "scenarios/scripts", "--golden", str(tmp_path / jobs), "--update", "--reason", "test",
                    "--duration", "40", "--jobs", jobs)
        assert p.returncode == 0, p.stdout + p.stderr
    names = sorted(x.name for x in (tmp_path / "1").iterdir())
    assert names == ["CHANGELOG.md", "script-737_cruise.json", "script-ball.json", "script-c1723.json"]
    for n in names:
        assert (tmp_path / "1" / n).read_bytes() == (tmp_path / "2" / n).read_bytes(), n


def test_failing_run_and_malformed_golden_are_reported_by_name(tmp_path):
    scen = tmp_path / "scen"
    scen.mkdir()
    (scen / "crash.yaml").write_text("name: crash\nduration_s: 200\ntruth:\n"
                                     "  manoeuvres: [{type: descend, alt_m: -400, rate_mps: 20}]\n")
    (scen / "bench.yaml").write_text("name: bench\nduration_s: 20\ntruth: {source: static}\n")
    (scen / "fine.yaml").write_text("name: fine\nduration_s: 20\ntruth: {source: static}\n")
    gold = tmp_path / "golden"
    assert harness("check", str(scen), "--golden", str(gold), "--update", "--reason", "new").returncode == 1  # crash fails
    assert (gold / "bench.json").exists() and (gold / "fine.json").exists()
    (gold / "bench.json").write_text("{not json")
    p = harness("check", str(scen), "--golden", str(gold))
    assert p.returncode == 1
    out = p.stdout
    assert any(line.startswith("crash") and "FAILED" in line and "ground" in line for line in out.splitlines()), out
    assert any(line.startswith("bench") and "malformed golden" in line for line in out.splitlines()), out
    assert any(line.startswith("fine") and line.rstrip().endswith("ok") for line in out.splitlines()), out
    # a scenario without a golden file is new, not silently passed
    (gold / "fine.json").unlink()
    p = harness("check", str(scen), "--golden", str(gold))
    assert p.returncode == 1 and "NEW: no golden file" in p.stdout


def test_every_golden_file_moved_with_a_reason_in_the_changelog(tmp_path):
    """A golden file is rewritten by `harness check --update --reason TEXT`, which writes its new
    hash, the reason and what moved into tests/golden/CHANGELOG.md; a golden moved otherwise (by
    hand, or by an --update without an entry) fails here. --update without a reason is refused."""
    from harness.check import CHANGELOG, golden_hash
    gold = ROOT / "tests" / "golden"
    log = (gold / CHANGELOG).read_text()
    missing = [f.name for f in sorted(gold.glob("*.json")) if golden_hash(f) not in log]
    assert not missing, f"golden files moved without a changelog entry: {missing}"
    p = harness("check", "scenarios/scripts", "--golden", str(tmp_path / "g"), "--update")
    assert p.returncode == 2 and "--reason" in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
