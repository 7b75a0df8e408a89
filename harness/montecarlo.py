"""``harness montecarlo``: seeded campaigns on dask.distributed, resumable, with consistency
statistics, error envelopes and sweeps.

A campaign of N runs uses seeds seed, seed+1, ..., seed+N-1 (the scenario's ``seed``). The
truth of the flight does not depend on the seed: it is flown once (truth/replay.py), scattered
to every worker, and each run replays it with its own sensor, GNSS and initial-error draws, so
a run's numbers depend on its seed only, not on the worker or the order. Each finished run is
written at once to ``DIR/runs/seed_<n>.npz`` (atomically); a campaign started again with the
same arguments reuses them. Per run only 1 Hz series are kept (|error|, sigma, NEES) for the
envelopes.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from harness import config
from harness.errors import RunError, Terminated, UserError
from harness.outputs.files import write_atomic, write_json

FIELDS_KEPT_HZ = 1.0


# ---------------------------------------------------------------- one run (on a worker)
def run_one(sc_dict, path, seed, rec):
    """One seeded run (on the shared truth ``rec`` of a simulated flight, or None); returns
    (seed, summary, series) or (seed, None, error text)."""
    from harness import api
    sc = config.Scenario.model_validate({**sc_dict, "seed": seed})
    try:
        r = api.run_scenario(sc, Path(path), truth=rec, keep_series=False, series_every_s=1.0 / FIELDS_KEPT_HZ)
    except (RunError, UserError) as e:
        r = getattr(e, "result", None)
        if r is None:
            return seed, None, str(e)
        # flown on the estimate, a flight that ended early is a run of the campaign: its path
        # figures up to there (containment lost), its summary's ``ended`` the reason
        if r.summary.get("path"):
            r.summary["path"]["ended_early"] = True
    return seed, r.summary, r.series


# ---------------------------------------------------------------- campaign
def _fingerprint(sc, runs):
    d = sc.model_dump(mode="json")
    return hashlib.sha256(json.dumps([d, runs], sort_keys=True).encode()).hexdigest()[:16]


def _save_run(folder, seed, summary, series):
    tmp = folder / f".seed_{seed}.tmp.npz"
    try:
        np.savez(tmp, summary=np.array(json.dumps(summary)), **series)
        os.replace(tmp, folder / f"seed_{seed}.npz")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _load_run(f):
    with np.load(f) as z:
        return json.loads(str(z["summary"])), {k: z[k] for k in z.files if k != "summary"}


def _stored(rdir, seeds):
    """The seeds whose saved runs load; an unreadable one (a disk fault, a foreign file) is
    removed with a warning and run again."""
    done = set()
    for s in seeds:
        f = rdir / f"seed_{s}.npz"
        if not f.exists():
            continue
        try:
            summ, _ = _load_run(f)
            if summ.get("seed") != s:
                raise ValueError(f"it holds seed {summ.get('seed')}")
        except Exception as e:  # noqa: BLE001 (numpy, zipfile and json each raise their own)
            print(f"harness: warning: {f} is unreadable ({type(e).__name__}: {str(e)[:80]}); seed {s} is run again",
                  file=sys.stderr)
            f.unlink(missing_ok=True)
            continue
        done.add(s)
    return done


def _stored_runs(sc, runs, folder):
    """The seeds a campaign's folder already holds, loadable (``_stored``), where it is this
    campaign's folder (its campaign.json's fingerprint); None where it is not, or not yet. A
    campaign started again with every run stored starts no workers."""
    man = Path(folder) / "campaign.json"
    try:
        fp = json.loads(man.read_text()).get("fingerprint")
    except (OSError, ValueError, UnicodeDecodeError, AttributeError):
        return None
    return _stored(Path(folder) / "runs", [sc.seed + i for i in range(runs)]) if fp == _fingerprint(sc, runs) else None


def start_client(workers, scheduler, scratch=None):
    from dask.distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError) as e:
            raise UserError(f"--scheduler: cannot reach {scheduler}: {e}") from None
    if scratch is not None:               # the scheduler's and the workers' scratch space: the campaign's
        import dask
        dask.config.set({"temporary-directory": scratch})
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=50, local_directory=scratch)
    return Client(cluster), cluster


def campaign(sc, path, runs, out, client, quiet=False, label=None, truth_cache=None, figures=True, done=None):
    """Run (or finish) one campaign into ``out``; returns the montecarlo.json dict. ``done``: the
    seeds already stored (``_stored_runs``), where they are known."""
    out = Path(out)
    rdir = out / "runs"
    rdir.mkdir(parents=True, exist_ok=True)
    seeds = [sc.seed + i for i in range(runs)]
    fp = _fingerprint(sc, runs)
    man = out / "campaign.json"
    if man.exists():
        try:
            old = json.loads(man.read_text())
        except (ValueError, UnicodeDecodeError):
            raise UserError(f"{man}: unreadable (not the JSON a campaign writes); delete {out} to start "
                            "afresh") from None
        if not isinstance(old, dict) or old.get("fingerprint") != fp:
            raise UserError(f"{out}: holds a different campaign (another scenario or --runs); "
                            "give another --out or delete it")
    else:
        write_json(man, {"fingerprint": fp, "runs": runs, "seeds": seeds})
    done = _stored(rdir, seeds) if done is None else done
    todo = [s for s in seeds if s not in done]
    t0 = time.perf_counter()
    failed = {}
    if todo:
        from dask.distributed import as_completed
        rec_f = None
        if shares_flight(sc):
            key = _truth_key(sc)
            hit = truth_cache.get(key) if truth_cache is not None else None
            if hit is None or isinstance(hit, Flight):
                rec = hit.result() if hit is not None else fly(sc, path)
                hit = client.scatter(rec, broadcast=True)
                if truth_cache is not None:
                    truth_cache[key] = hit
            rec_f = hit
        d = sc.model_dump(mode="json")
        futs = [client.submit(run_one, d, str(path), s, rec_f, pure=False) for s in todo]
        if figures:
            from harness.outputs import plots  # noqa: F401  (matplotlib's import while the workers run, not after)
        bar = _bar(len(seeds), len(done), quiet, label or sc.name)
        try:
            for f in as_completed(futs):
                seed, summ, series = f.result()
                if summ is None:
                    failed[seed] = series
                else:
                    _save_run(rdir, seed, summ, series)
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
            for f in futs:
                f.cancel()
    result = aggregate(out, seeds, failed, sc, time.perf_counter() - t0, figures=figures)
    return result, len(todo) - len(failed), len(done)


def shares_flight(sc):
    """Whether a campaign's runs share one flight: not a recorded log (each run reads it, its own
    truth), nor a flight flown on the estimate (each run's flight is its own navigator's)."""
    return sc.truth.source != "recorded" and sc.autopilot.flies_on == "truth"


def _truth_key(sc):
    """What a campaign's shared flight depends on: campaigns with the same key share it (the air
    is in the flight when an aiding sensor is on, so that is part of it)."""
    air = any(getattr(sc, n).enabled for n in ("baro", "mag", "airdata"))
    return json.dumps([sc.truth.model_dump(mode="json"), sc.duration_s, sc.ins.gravity_model, air], sort_keys=True)


def fly(sc, path):
    """A campaign's flight, flown once (truth/replay.py), in the feed's own blocks."""
    from harness import build
    from harness.truth import replay
    with build.named(path, sc):
        source = build.truth_source(sc, path)
    return replay.record(source, sc.duration_s, max(1, int(round(build.CHUNK_S * source.rate_hz))))


class Flight(threading.Thread):
    """The first campaign's flight, flown in a thread while the workers start (they are other
    processes; the flight takes about as long as they do); ``result()`` waits for it and raises
    what flying it raised."""

    def __init__(self, sc, path):
        super().__init__(daemon=True, name="harness-flight")
        self.args_, self.rec, self.error = (sc, path), None, None
        self.start()

    def run(self):
        try:
            self.rec = fly(*self.args_)
        except BaseException as e:        # raised in the campaign, where it would have been flown
            self.error = e

    def result(self):
        self.join()
        if self.error is not None:
            raise self.error
        return self.rec


def _bar(total, initial, quiet, label):
    """A tqdm bar on a terminal; none under --quiet or when stderr is a file or a pipe (a log
    gets no carriage returns; the campaign's lines say what finished)."""
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm
    return tqdm(total=total, initial=initial, unit="run", desc=label, file=sys.stderr, leave=False,
                bar_format="{desc}: {n}/{total} runs |{bar}| {rate_fmt} [{elapsed}<{remaining}]")


def aggregate(out, seeds, failed, sc, wall_s, figures=True):
    """montecarlo.json, runs.csv and (with ``figures``) the plots from the stored runs."""
    rdir = Path(out) / "runs"
    summaries, series = [], []
    for s in seeds:
        f = rdir / f"seed_{s}.npz"
        if f.exists():
            a, b = _load_run(f)
            summaries.append(a)
            series.append(b)
    ok = [s["seed"] for s in summaries]
    n = len(summaries)
    if n == 0:
        raise RunError(f"every run failed; first: seed {min(failed)}: {failed[min(failed)]}")
    nees = [s["consistency"]["nees_mean"] for s in summaries if "consistency" in s]
    nis = [s["consistency"]["nis_mean"] for s in summaries if "consistency" in s]
    nis_dof = summaries[0].get("consistency", {}).get("nis_dof", 6)
    nees_dof = summaries[0].get("consistency", {}).get("nees_dof", 9)

    res = {
        "runs": n, "seeds": ok, "scenario": sc.name, "duration_s": sc.duration_s, "filter_model": sc.filter.model,
        "configuration": summaries[0].get("configuration"),
        "nees_mean": float(np.mean(nees)) if nees else None, "nees_dof": nees_dof,
        "nees_bounds_95": _bounds_95(n * nees_dof, n),
        "nis_mean": float(np.mean(nis)) if nis else None, "nis_dof": nis_dof,
        "nis_bounds_95": _bounds_95(n * nis_dof, n),
        "within_3sigma_min": _within_min(summaries),
        **epochs_in_band(series, (("nees", "t", "nees", nees_dof), ("nis", "nis_t", "nis", nis_dof))),
        **_accuracy([s["errors"] for s in summaries], [s.get("outages", []) for s in summaries]),
        "failed": [{"seed": k, "error": v} for k, v in sorted(failed.items())],
        "wall_s": round(wall_s, 3),
    }
    paths = [s["path"] for s in summaries if s.get("path") and s["path"].get("epochs")]
    if paths:
        res["path"] = path_figures(paths)
    smoothed = [s["smoothed"] for s in summaries if s.get("smoothed")]
    if smoothed:                     # filter.smoother rts: the same figures of the smoothed estimates
        sn = [x["consistency"]["nees_mean"] for x in smoothed if x["consistency"]["nees_mean"] is not None]
        res["smoothed"] = {"runs": len(smoothed), "nees_mean": float(np.mean(sn)) if sn else None, "nees_dof": 9,
                           "nees_bounds_95": _bounds_95(max(len(sn), 1) * 9, max(len(sn), 1)),
                           **epochs_in_band(series, (("nees", "smoothed_t", "smoothed_nees", 9),)),
                           **_accuracy(smoothed, [x["outages"] for x in smoothed])}
    blocks = [s["integrity"] for s in summaries if s.get("integrity", {}).get("epochs")]
    from harness.sensors.faults import injected
    faulted = injected(sc)
    if blocks:
        from harness import integrity
        res["integrity"] = integrity.campaign(blocks, faulted)
    res["warnings"] = consistency_warnings(res, series)
    if blocks:
        res["warnings"] += integrity.campaign_warnings(res["integrity"], faulted)
    out = Path(out)
    write_json(out / "montecarlo.json", res)
    _runs_csv(out / "runs.csv", summaries)
    if not figures:
        return res
    from harness.outputs import plots
    from harness.build import configuration_label, outages
    title = f"{sc.name} ({configuration_label(res['configuration'])})" if res.get("configuration") else sc.name
    plots.envelopes(out / "envelopes.png", series, outages(sc.gnss), title, n)
    plots.consistency(out / "consistency.png", series, n, nis_dof, res, title)
    rows = [x["integrity"] for x in series if "integrity" in x and len(x["integrity"])]
    if rows:
        plots.stanford(out / "stanford.png", np.vstack(rows), sc.integrity.alert_limit_h_m,
                       f"{title}: {n} runs, {sum(len(r) for r in rows)} epochs")
    for i, o in enumerate(res["outages"]):
        drifts = [s["outages"][i]["horiz_drift_max_m"] for s in summaries]
        if o["horiz_drift_max_m"]["mean"] is not None:       # an outage beyond the run has nothing to draw
            plots.drift_histogram(out / f"outage_{i + 1}_drift.png", [d for d in drifts if d is not None], o, title)
    return res


def _ensemble(times, values):
    """Per epoch common to the runs (the same times in each: one scenario), the mean over the
    runs of the finite values and how many runs gave one."""
    keys = [np.round(np.asarray(t, float), 6) for t in times]
    common = keys[0]
    for k in keys[1:]:
        common = np.intersect1d(common, k)
    sums, counts = np.zeros(common.size), np.zeros(common.size)
    for k, v in zip(keys, values):
        _, ia, ib = np.intersect1d(k, common, return_indices=True)
        x = np.asarray(v, float)[ia]
        ok = np.isfinite(x)
        sums[ib[ok]] += x[ok]
        counts[ib[ok]] += 1
    return common, sums, counts


def epochs_in_band(series, tests):
    """montecarlo.json's per-epoch test (../shared/interface.md): at each epoch the mean NEES over
    the campaign's runs against the two-sided 95 % band of chi-square(dof x runs) / runs, and the
    fraction of epochs inside it (0.95 for a consistent filter; a time-averaged NEES hides a
    mistuned one); the same for the NIS at each fix, and for the smoothed NEES at the smoother's
    nodes. ``tests``: (name, time key, value key, dof) per figure. Epochs where fewer than all
    runs have a value are left out."""
    out = {}
    for name, t_key, v_key, dof in tests:
        have = [s for s in series if t_key in s and v_key in s]
        mean = np.empty(0)
        if len(have) >= 2 and dof:
            n = len(have)
            _, sums, counts = _ensemble([s[t_key] for s in have], [s[v_key] for s in have])
            mean = sums[counts == n] / n
        if not mean.size:
            out.update({f"{name}_{k}": None for k in ("epochs_in_band", "epoch_band_95", "epochs_effective",
                                                      "epoch_floor", "epochs_above_band", "epochs_below_band")})
            out[f"{name}_epochs"] = 0
            continue
        lo, hi = _bounds_95(n * dof, n)
        n_eff = _effective(mean)
        out[f"{name}_epochs_in_band"] = round(float(np.mean((mean >= lo) & (mean <= hi))), 5)
        out[f"{name}_epoch_band_95"] = [lo, hi]
        out[f"{name}_epochs"] = int(mean.size)
        out[f"{name}_epochs_effective"] = round(n_eff, 1)
        out[f"{name}_epoch_floor"] = round(epoch_floor(n_eff), 4)
        out[f"{name}_epochs_above_band"] = round(float(np.mean(mean > hi)), 5)
        out[f"{name}_epochs_below_band"] = round(float(np.mean(mean < lo)), 5)
    return out


def _effective(x):
    """How many independent epochs a correlated series is worth: n / (1 + 2 sum of its
    autocorrelation up to the first lag where that is not positive), the variance inflation of a
    mean (or a fraction) of serially correlated samples. One epoch's ensemble NEES follows the
    next (the filter's errors change over tens of seconds): 600 epochs of the default flight are
    worth 10-30."""
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    if n < 3 or not np.any(x):
        return float(n)
    f = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    ac = ac / ac[0]
    stop = np.flatnonzero(ac[1:] <= 0.0)
    k = stop[0] + 1 if stop.size else n
    return float(n / (1.0 + 2.0 * ac[1:k].sum()))


def epoch_floor(n_eff, p=0.95):
    """The lowest fraction of epochs inside the per-epoch 95 % band that a consistent filter
    gives: three binomial sigmas under 0.95 for ``n_eff`` independent epochs."""
    return p - 3.0 * (p * (1.0 - p) / max(n_eff, 1.0)) ** 0.5


def consistency_warnings(res, series):
    """montecarlo.json's ``warnings``: each per-epoch test a campaign fails (NEES, NIS, the
    smoothed NEES), with how it fails (the share of epochs over the band, over-confident, and
    under it, conservative) and, for the NEES, the error column furthest from its sigma (the
    mean over runs and epochs of (error / sigma)^2, 1 for a consistent filter)."""
    out = []
    blocks = [("", res, ("nees", "nis"))] + ([("smoothed ", res["smoothed"], ("nees",))] if "smoothed" in res else [])
    for tag, r, names in blocks:
        for name in names:
            frac, floor = r.get(f"{name}_epochs_in_band"), r.get(f"{name}_epoch_floor")
            if frac is None or frac >= floor:
                continue
            text = (f"{tag}{name.upper()} inside its per-epoch 95 % band at {frac:.3f} of {r[f'{name}_epochs']} "
                    f"epochs, under the {floor:.3f} a consistent filter gives ({r[f'{name}_epochs_effective']:.0f} "
                    f"independent epochs): over-confident at {r[f'{name}_epochs_above_band']:.0%} of them, "
                    f"conservative at {r[f'{name}_epochs_below_band']:.0%}")
            if name == "nees" and not tag:
                text += _worst_columns(series)
            out.append(text)
    return out


COLUMN_OFF = 1.5       # a warning names an error column whose mean (error/sigma)^2 is beyond 1.5 or under 1/1.5


def _worst_columns(series):
    """'; (error/sigma)^2 ...': the error columns furthest over and under 1, over the runs."""
    from harness.layout import Err9
    have = [s for s in series if "abs_err" in s and "sig" in s]
    if not have:
        return ""
    n = min(len(s["abs_err"]) for s in have)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.stack([(s["abs_err"][:n].astype(float) / s["sig"][:n]) ** 2 for s in have])
    r[~np.isfinite(r)] = np.nan
    if not np.isfinite(r).any():
        return ""
    with np.errstate(invalid="ignore"):
        col = np.nanmean(r, axis=(0, 1))
    names = [c.name.lower() for c in Err9 if c is not Err9.SIZE]
    ok = np.isfinite(col)
    hi, lo = int(np.nanargmax(col)), int(np.nanargmin(col))
    parts = []
    if ok[hi] and col[hi] > COLUMN_OFF:
        parts.append(f"{names[hi]} {col[hi]:.2f}")
    if ok[lo] and col[lo] < 1 / COLUMN_OFF:
        parts.append(f"{names[lo]} {col[lo]:.2f}")
    return f"; (error/sigma)^2, 1 when consistent: {', '.join(parts)}" if parts else ""


def _stat(vals):
    """mean, p95 and max over the runs that have the figure (an outage beyond the run has none)."""
    v = np.asarray([x for x in vals if x is not None], float)
    if not v.size:
        return {"mean": None, "p95": None, "max": None}
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "max": float(v.max())}


def _accuracy(errors, outages):
    """montecarlo.json's position RMS and outage drift over the runs, from each run's errors
    block and outages list (summary.json's, or its smoothed block's)."""
    return {"pos_rms_m": {k: {kk: vv for kk, vv in _stat([e["pos_rms_m"][k] for e in errors]).items() if kk != "max"}
                          for k in ("horiz", "3d")},
            "outages": [{"start_s": o["start_s"], "end_s": o["end_s"],
                         "horiz_drift_max_m": _stat([r[i]["horiz_drift_max_m"] for r in outages])}
                        for i, o in enumerate(outages[0] if outages else [])]}


def path_figures(paths):
    """montecarlo.json's ``path``: each run's 95 % and largest path errors over the runs (mean,
    p95, max), and with an RNP the containment: the fraction of runs whose cross-track TSE stayed
    within 2 x RNP at every epoch, with its Clopper-Pearson 95 % interval (the runs are
    independent; neighbouring epochs are not; a flight ended early on its estimate is not
    contained), and the fraction of all epochs within 1x and 2x."""
    from scipy.special import betaincinv
    out = {k: _stat([p[k] for p in paths]) for k in ("tse_xtrack_95_m", "nse_xtrack_95_m", "fte_xtrack_95_m",
                                                    "tse_vert_95_m", "nse_vert_95_m", "fte_vert_95_m")}
    out["tse_xtrack_max_m"] = _stat([p["max"]["tse_xtrack_m"] for p in paths])
    out["runs"] = len(paths)
    rnp = [p for p in paths if p.get("rnp_epochs")]
    if rnp:
        n, k = len(rnp), sum(1 for p in rnp if p["within_2x_rnp"] >= 1.0 and not p.get("ended_early"))
        lo = float(betaincinv(k, n - k + 1, 0.025)) if k > 0 else 0.0
        hi = float(betaincinv(k + 1, n - k, 0.975)) if k < n else 1.0
        epochs = sum(p["rnp_epochs"] for p in rnp)
        out.update(rnp_nm=rnp[0]["rnp_nm"], runs_contained=k, runs_with_rnp=n, contained_fraction=k / n,
                   contained_interval_95=[round(lo, 6), round(hi, 6)],
                   within_1x_rnp=sum(p["within_1x_rnp"] * p["rnp_epochs"] for p in rnp) / epochs,
                   within_2x_rnp=sum(p["within_2x_rnp"] * p["rnp_epochs"] for p in rnp) / epochs)
    return out


def _within_min(summaries):
    """Per error axis, the smallest fraction of epochs inside 3 sigma over the runs."""
    w = [s["consistency"].get("within_3sigma") for s in summaries if "consistency" in s]
    w = [x for x in w if x]
    if not w:
        return None
    return {k: min((x[k] for x in w if x.get(k) is not None), default=None) for k in w[0]}


def _bounds_95(dof, runs):
    """The two-sided 95 % interval of a mean over ``runs`` of chi-square variables whose sum has
    ``dof`` degrees of freedom: scipy.special's quantiles (scipy.stats.chi2.ppf's own, without
    its second of import in the campaign and in every worker)."""
    from scipy.special import chdtri
    return [float(chdtri(dof, 1.0 - p)) / runs for p in (0.025, 0.975)]


def _runs_csv(path, summaries):
    from harness.check import flatten
    rows = [flatten(s) for s in summaries]
    keys = ["seed"] + sorted({k for r in rows for k, v in r.items() if isinstance(v, (int, float)) and k != "seed"})
    lines = [",".join(keys)] + [",".join("" if r.get(k) is None else f"{r[k]:.10g}" for k in keys) for r in rows]
    write_atomic(path, "\n".join(lines) + "\n")


# ---------------------------------------------------------------- sweeps and the command
def _split_values(text):
    """'a,b,[1, 2],{x: 1}' -> ['a', 'b', '[1, 2]', '{x: 1}']: commas inside brackets stay."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur.strip())
    return out


def parse_sweeps(items):
    import yaml
    out = []
    for it in items or []:
        if "=" not in it:
            raise UserError(f"--sweep {it!r}: expected KEY=V1,V2,... (e.g. imu.grade=tactical,commercial_mems)")
        k, v = it.split("=", 1)
        vals = _split_values(v)
        if not vals:
            raise UserError(f"--sweep {k}: no values")
        out.append((k.strip(), [yaml.safe_load(x) for x in vals], vals))
    return out


def main(a):
    if a.runs < 1:
        raise UserError("--runs: must be at least 1")
    ov = config.parse_overrides(a.set)
    sweeps = parse_sweeps(a.sweep)
    points = [[]]
    for k, vals, texts in sweeps:
        points = [p + [(k, v, t)] for p in points for v, t in zip(vals, texts)]
    scs = []
    for p in points:
        sc, path = config.load(a.scenario, ov + [(k, v) for k, v, _ in p], duration_s=a.duration)
        if sc.autopilot.type == "ardupilot":
            raise UserError(f"{path}: autopilot.type: 'ardupilot' flies each run's own closed-loop flight on its "
                            "sensors, which a campaign cannot share between seeds; run its seeds with harness run "
                            "--seed")
        scs.append((sc, path, p))
    out = Path(a.out) if a.out else Path("runs") / f"{scs[0][0].name}-montecarlo"
    folders = [out / _safe(",".join(f"{k}={t}" for k, _, t in p)) if p else out for _, _, p in scs]
    from harness.outputs.files import check_out
    check_out(out, [p for _, p, _ in scs], kind="campaign")
    if sweeps:
        _mark_sweep(out, points, a.runs)
    elif (out / "sweep.json").is_file():
        raise UserError(f"--out {out}: holds a swept campaign; give another folder for a campaign without --sweep")
    workers = a.workers or os.cpu_count() or 1
    results, counts = [], []
    cache = {}
    client = cluster = stopped = None
    with _scratch(out) as scratch:
        try:
            t0 = time.perf_counter()
            first = scs[0][0]
            stored = [_stored_runs(sc, a.runs, f) for (sc, _, _), f in zip(scs, folders)]
            if not all(s is not None and len(s) == a.runs for s in stored):
                with _signals_held():
                    if shares_flight(first):               # flown while the workers start
                        cache[_truth_key(first)] = Flight(first, scs[0][1])
                    client, cluster = start_client(workers, a.scheduler, scratch)
            startup = time.perf_counter() - t0
            for (sc, path, p), folder, done in zip(scs, folders, stored):
                name = ",".join(f"{k}={t}" for k, _, t in p)
                res, ran, reused = campaign(sc, path, a.runs, folder, client, quiet=a.quiet, label=name or sc.name,
                                            figures=not a.no_plots, truth_cache=cache, done=done)
                results.append((name, folder, res))
                counts.append((ran, reused))
        except KeyboardInterrupt as e:
            stopped = e
        finally:
            stopped = _close(client, cluster) or stopped
    if stopped is not None:
        how = "terminated" if isinstance(stopped, Terminated) else "interrupted"
        print(f"harness: {how}; finished runs are kept, run the same command again to resume", file=sys.stderr)
        return 143 if isinstance(stopped, Terminated) else 130
    if sweeps:
        _comparison(out, results)
    for name, folder, res in results:
        _print(name or res["scenario"], folder, res)
    # the campaigns' own time is montecarlo.json's wall_s; reused runs are not counted as run
    wall = sum(r["wall_s"] for _, _, r in results)
    ran, reused = sum(c[0] for c in counts), sum(c[1] for c in counts)
    who = f"{workers} workers" if not a.scheduler else "the cluster"
    rate = f", {ran / wall:.2f} runs/s" if ran and wall > 0 else ""
    started = f"; {startup:.1f} s to start the workers" if client is not None else "; no workers started"
    print(f"{ran} runs in {wall:.1f} s ({who}{rate})" + (f", {reused} reused from an earlier start" if reused else "") +
          started)
    return 0


@contextmanager
def _signals_held():
    """While the flight's thread and the local workers start, Ctrl-C and SIGTERM are held back
    from this process and its workers, and answered as soon as they have started, in this
    thread: one line and 130 (143), never a signal inside dask's start-up (which leaves a
    half-made cluster and pages of tracebacks). SIGINT is ignored meanwhile, so that the workers
    inherit the ignoring (Python then installs no handler of its own in them) and a terminal's
    Ctrl-C, sent to the whole group, never reaches one; SIGTERM is blocked, and delivered once
    unblocked. A Ctrl-C to the group meanwhile is not lost: a sentinel child in the group, with
    the default actions, dies of it, and its death is read afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    # both blocked across the fork: a Ctrl-C that comes as the sentinel starts stays pending in it
    # until it has the default actions (it then dies of it), and is discarded here as SIGINT is
    # ignored (before, one that came between the fork and the sentinel's own setup made the
    # sentinel exit 0 and was lost: the campaign ran on and exited 0, seen under load)
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    sentinel = _sentinel()
    old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)      # a SIGTERM held meanwhile: raised here
        got = _sentinel_end(sentinel)
        if got == signal.SIGINT:
            raise KeyboardInterrupt()
        if got in (signal.SIGTERM, signal.SIGHUP):
            raise Terminated()


def _sentinel():
    """A child that waits with the default signal actions, to die of the group's Ctrl-C (or
    SIGTERM); None where no process can be had."""
    try:
        pid = os.fork()
    except OSError:
        return None
    if pid == 0:                                    # pragma: no cover (ends by a signal or SIGKILL)
        try:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
                signal.signal(sig, signal.SIG_DFL)
            signal.pthread_sigmask(signal.SIG_SETMASK, set())      # (a signal pending since the fork: delivered)
            while True:
                signal.pause()
        finally:
            os._exit(0)
    return pid


def _sentinel_end(pid):
    """The signal the sentinel died of, or None (then it is stopped)."""
    if pid is None:
        return None
    done, status = os.waitpid(pid, os.WNOHANG)
    if done == 0:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        return None
    return os.WTERMSIG(status) if os.WIFSIGNALED(status) else None


@contextmanager
def _scratch(out):
    """A temporary folder beside the campaign's for everything its processes write on the side
    (dask's scratch space, a worker's smoother and JSBSim files: TMPDIR for the workers),
    removed at the end, however it ends; one that a killed campaign left is removed by the next
    (its name is that of a killed run's temporary folder: files.remove_stale)."""
    import shutil
    import tempfile
    from harness.outputs.files import remove_stale
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(out)
    tempfile.gettempdir()                 # this process's own stays the system's
    folder = tempfile.mkdtemp(prefix=f".{out.name}.tmp-{os.getpid()}-", dir=out.parent)
    old = os.environ.get("TMPDIR")
    os.environ["TMPDIR"] = folder
    try:
        yield folder
    finally:
        if old is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = old
        shutil.rmtree(folder, ignore_errors=True)


def _close(client, cluster):
    """Stop the client and the local workers, quietly; a Ctrl-C or SIGTERM that arrives
    meanwhile (or was held until now) does not stop the closing: it is returned, to be
    answered as any other."""
    import logging
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    stopped = None
    for part in (client, cluster):
        if part is None:
            continue
        try:
            part.close()
        except KeyboardInterrupt as e:
            stopped = e
        except Exception:  # noqa: BLE001 (a worker already gone: nothing to add)
            pass
    return stopped


def _mark_sweep(out, points, runs):
    """sweep.json at the top of a swept campaign: what marks the folder as a campaign (its points
    are campaigns of their own), so that it resumes and re-runs in place; a different sweep is
    refused rather than mixed into it."""
    what = {"sweep": [[[k, t] for k, _, t in p] for p in points], "runs": runs}
    man = Path(out) / "sweep.json"
    if (Path(out) / "campaign.json").is_file():
        raise UserError(f"--out {out}: holds a campaign without --sweep; give another folder for a swept one")
    if man.is_file():
        try:
            old = json.loads(man.read_text())
        except (ValueError, UnicodeDecodeError, OSError):
            old = None
        if old != what:
            raise UserError(f"{out}: holds a different sweep (other --sweep values or --runs); give another --out or "
                            "delete it")
        return
    Path(out).mkdir(parents=True, exist_ok=True)
    write_json(man, what)


def _safe(name):
    return "".join(c if c.isalnum() or c in "=.,-_" else "_" for c in name)[:120]


def _print(name, folder, r):
    print(f"{name}: {r['runs']} runs, {_figures(r)}" + (f", {len(r['failed'])} failed" if r["failed"] else "")
          + f"  -> {folder}/")
    if "smoothed" in r:
        print(f"{name} smoothed: {_figures(r['smoothed'])}")
    i = r.get("integrity")
    if i:
        rate = (f", detections {i['detections']} of {i['tested_epochs']} tested epochs (p_fa {i['p_fa']:g})"
                if "detection_rate" in i else "")
        print(f"{name} integrity: {i['epochs']} epochs, misleading {i['misleading_epochs']}, hazardous "
              f"{i['hazardous_epochs']}, available {i['available_fraction']:.3f}{rate}")
    for w in r.get("warnings", []):
        print(f"harness: warning: {name}: {w}", file=sys.stderr)


def _figures(r):
    """A campaign's line: the time-averaged NEES (display), the per-epoch test that judges it
    (the fraction of epochs in band and the floor of a consistent filter), the accuracy."""
    nees = f"{r['nees_mean']:.2f}" if r["nees_mean"] is not None else "-"
    if r.get("nees_epochs_in_band") is not None:
        ok = "consistent" if r["nees_epochs_in_band"] >= r["nees_epoch_floor"] else "NOT consistent"
        nees += (f" (in its per-epoch band at {r['nees_epochs_in_band']:.3f} of {r['nees_epochs']} epochs, "
                 f"at least {r['nees_epoch_floor']:.3f} when consistent: {ok})")
    path = r.get("path")
    route = ""
    if path:
        route = f", 95 % cross-track TSE {path['tse_xtrack_95_m']['mean']:.1f} m (p95 {path['tse_xtrack_95_m']['p95']:.1f})"
        if "contained_fraction" in path:
            lo, hi = path["contained_interval_95"]
            route += (f", within 2 x RNP {path['runs_contained']} of {path['runs_with_rnp']} runs "
                      f"({lo:.3f}-{hi:.3f}, 95 %)")
    return (f"NEES {nees}, horizontal RMS {r['pos_rms_m']['horiz']['mean']:.2f} m (p95 {r['pos_rms_m']['horiz']['p95']:.2f})"
            + "".join(f", outage {o['start_s']:g}-{o['end_s']:g} s drift {o['horiz_drift_max_m']['mean']:.1f} m "
                      f"(p95 {o['horiz_drift_max_m']['p95']:.1f})" for o in r["outages"]
                      if o["horiz_drift_max_m"]["mean"] is not None) + route)


def _comparison(out, results):
    """comparison.md: a row per point, its forward figures and, for a point with the smoother,
    the smoothed ones beside them (a sweep over filter.smoother differs where it acts), and the
    configuration each point ran."""
    from harness.build import configuration_label
    head = ["point", "runs", "NEES", "NEES 95 %", "horiz RMS mean m", "horiz RMS p95 m", "outage drift mean m",
            "outage drift p95 m", "smoothed NEES", "smoothed horiz RMS mean m", "smoothed outage drift mean m",
            "failed", "configuration"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def drift(r):
        o = r["outages"][0]["horiz_drift_max_m"] if r.get("outages") else None
        return o if o and o["mean"] is not None else None
    for name, _, r in results:
        o, sm = drift(r), r.get("smoothed")
        so = drift(sm) if sm else None
        lines.append("| " + " | ".join([
            name, str(r["runs"]), f"{r['nees_mean']:.2f}" if r["nees_mean"] is not None else "-",
            "{:.2f}-{:.2f}".format(*r["nees_bounds_95"]), f"{r['pos_rms_m']['horiz']['mean']:.2f}",
            f"{r['pos_rms_m']['horiz']['p95']:.2f}", f"{o['mean']:.1f}" if o else "-", f"{o['p95']:.1f}" if o else "-",
            f"{sm['nees_mean']:.2f}" if sm and sm["nees_mean"] is not None else "-",
            f"{sm['pos_rms_m']['horiz']['mean']:.2f}" if sm else "-", f"{so['mean']:.1f}" if so else "-",
            str(len(r["failed"])), configuration_label(r["configuration"]) if r.get("configuration") else "-"]) + " |")
    Path(out).mkdir(parents=True, exist_ok=True)
    write_atomic(Path(out) / "comparison.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
