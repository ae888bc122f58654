"""``quadlink train``: fly the data and train/export the network gains of both weight sets (thesis Fig. 1.2).

    quadlink train [--set digital|thesis|all] [--method bp|lm|rbf|all] [--samples N] [--seed S]
                   [--out DIR] [--data FILE] [--data-out FILE] [--quick] [--epochs E]
                   [--workers W] [--bp-optimizer sgd|gd] [--bp-batch B]
                   [--nmse-threshold X] [--max-attempts A] [--source inprocess|synthetic]
                   [--flight-duration S] [--no-progress]

One command does everything for the chosen sets (default both): fly each set's data
(``gains.dataset.SETS``; all flights of all sets in one pool of ``--workers`` processes), then
train every (set, method) as one job — the six channels of a job as one batched model — on the
same pool, longest jobs first.  Per channel: train, measure MSE/RMSE/NMSE on train/val/test (in k
units, after the flight clamp); channels whose validation NMSE misses the threshold are retrained
together with new initialisations, up to ``--max-attempts`` (RBF least squares is deterministic:
one attempt); the best attempt by validation error is kept and the report says so.

Writes per set ``{out}/{set}/{bp,lm,rbf}.npz``, ``check_split.npz``, ``report.json``, ``report.md``
(default ``out`` = ``quadlink/control/weights``); the data sets go to ``gains/data/{set}.npz`` (with
``--out DIR`` or ``--quick``: ``DIR/{set}/dataset.npz``, so no other run overwrites them; not
shipped) unless ``--data`` names one to reuse.  Prints its wall time.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import multiprocessing as mp
import os
import shlex
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from gains import dataset as ds_mod
from gains.fit import ChannelData, Normalisation, binned_floor, fit_normalisation, metrics, normalised
from quadlink.control.networks import CHANNELS, MLP, RBF, NetworkGain

log = logging.getLogger(__name__)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "quadlink" / "control" / "weights"
DATA_DIR = Path(__file__).resolve().parent / "data"  # not shipped (gains/data/.gitignore)
METHOD_ORDER = ("bp", "lm", "rbf")
DESCRIPTIONS = {
    "bp": "ABPSMC, 2-16-16-1 tanh, backpropagation gradient descent (Eq. 5.6)",
    "lm": "ALMSMC, 2-16-1 tanh, Levenberg-Marquardt (Eq. 5.26)",
    "rbf": "ARBFSMC, Gaussian RBF on a grid, least-squares output weights",
}
CHECK_N = 1000  # samples per channel in the shipped check split
BP_OPTIMIZER_NOTES = {
    "sgd": lambda b: (
        f"mini-batch gradient descent (Eq. 5.6 on Eq. 5.3's sum over each batch of {b} "
        "patterns), lr 0.001 per pattern, shuffled each epoch, no momentum"
    ),
    "gd": lambda b: "full-batch gradient descent on the mean squared error, lr 0.001 (MATLAB traingd)",
}
LOG_EVERY = 50  # epochs between the workers' progress lines
#: Relative cost of one job per method (orders the job queue: longest first).
_COST = {"lm": 3.0, "bp": 2.0, "rbf": 1.0}


class UsageError(ValueError):
    """A bad command-line value: reported as one line, exit code 2."""


def data_path(set_name: str) -> Path:
    """Where ``quadlink train`` saves (and ``gains.experiments`` read) a set's data."""
    return DATA_DIR / f"{set_name}.npz"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadlink train", description=__doc__.split("\n")[0])
    p.add_argument("--set", choices=(*ds_mod.SETS, "all"), default="all", help="weight set (default all)")
    p.add_argument("--method", choices=(*METHOD_ORDER, "all"), default="all")
    p.add_argument("--samples", type=int, default=None, help="samples per channel (default 1000000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="root of the weights directories {out}/{set} (default quadlink/control/weights; "
        "--quick: gains/data/quick)",
    )
    p.add_argument("--data", type=Path, default=None, help="reuse this data set .npz (one --set only)")
    p.add_argument(
        "--data-out", type=Path, default=None, help="where a generated data set is saved (one set)"
    )
    p.add_argument("--source", choices=("inprocess", "synthetic"), default="inprocess")
    p.add_argument("--quick", action="store_true", help="small run: 20000 samples, 100 epochs")
    p.add_argument("--epochs", type=int, default=None, help="max epochs (default 1000; --quick 100)")
    p.add_argument("--workers", type=int, default=2, help="processes for flights and training (default 2)")
    p.add_argument(
        "--bp-optimizer",
        choices=("sgd", "gd"),
        default="sgd",
        help="sgd: mini-batch gradient descent (default, thesis Eq. 5.3/5.6); gd: full batch (evidence)",
    )
    p.add_argument("--bp-batch", type=int, default=None, help="BP mini-batch size (default 256)")
    p.add_argument("--nmse-threshold", type=float, default=0.5)
    p.add_argument("--max-attempts", type=int, default=3)
    p.add_argument("--flight-duration", type=float, default=None, help="seconds per data flight (cap)")
    p.add_argument("--no-progress", action="store_true")
    return p


# ----------------------------------------------------------------------------------------------
# one job: one method on the six channels of one set (runs in a worker)


def _predictor(kind: str, net: Any, norm: Normalisation) -> NetworkGain:
    if kind == "rbf":
        model = RBF(net["centres"], net["width"], net["weights"], net["bias"])
    else:
        model = MLP(tuple(net[0::2]), tuple(net[1::2]))
    return NetworkGain(model, norm)


def _slot() -> int:
    """tqdm line of this process: 0 in the main process, the pool worker's number in a worker."""
    ident = getattr(mp.current_process(), "_identity", ())
    return int(ident[0]) if ident else 0


def _epoch_bar(desc: str, total: int, n: int, enabled: bool) -> tuple[Any, Any]:
    """A tqdm bar over epochs and the trainers' ``on_epoch`` callback feeding it."""
    from tqdm import tqdm

    bar = tqdm(
        total=total, desc=desc, unit="epoch", position=_slot(), leave=False, disable=None if enabled else True
    )

    def on_epoch(epoch: int, tr: np.ndarray, va: np.ndarray) -> None:
        live = np.isfinite(va)
        bar.update(epoch - bar.n)
        if live.any():
            bar.set_postfix_str(f"{int(live.sum())}/{n} training, val MSE {np.nanmax(va):.3g}", refresh=False)
        if epoch % LOG_EVERY == 0:  # a trace for runs without a terminal
            log.info("  %s: epoch %d, %d/%d networks still training", desc, epoch, int(live.sum()), n)

    return bar, on_epoch


def train_job(job: tuple[str, str, str, dict[str, Any]]) -> dict[str, Any]:
    """Train ``method`` on all six channels of the data set at ``path`` with the retrain loop →
    {"set", "method", "results": [{channel, net, norm, row}], "seconds"}."""
    import torch

    torch.set_num_threads(1)
    if not logging.getLogger().handlers:  # a spawned worker: same format as the command's
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    set_name, method, path, opts = job
    t0 = time.perf_counter()
    data = ds_mod.load(Path(path))
    chans = [data.channels[ch] for ch in CHANNELS]
    norms = [fit_normalisation(cd) for cd in chans]
    tr = [normalised(cd, nm, "train") for cd, nm in zip(chans, norms, strict=True)]
    va = [normalised(cd, nm, "val") for cd, nm in zip(chans, norms, strict=True)]
    kind = "rbf" if method == "rbf" else "mlp"
    best: list[dict[str, Any] | None] = [None] * len(chans)
    attempts = [0] * len(chans)
    pending = list(range(len(chans)))
    max_attempts = 1 if method == "rbf" else max(1, opts["max_attempts"])
    for attempt in range(max_attempts):
        seeds = [opts["seed"] * 1000 + c * 10 + attempt for c in pending]
        if method == "rbf":
            from gains.rbf import RBFConfig, train_rbf

            out = [train_rbf(*tr[c], *va[c], RBFConfig()) for c in pending]
            for c, (net, _) in zip(pending, out, strict=True):  # the online gain's parameters
                net["online"] = online_params(data.meta["law"][c], net, norms[c])
        else:
            bar, cb = _epoch_bar(
                f"{set_name} {method} attempt {attempt + 1}", opts["epochs"], len(pending), opts["progress"]
            )
            args = ([tr[c][0] for c in pending], [tr[c][1] for c in pending])
            args += ([va[c][0] for c in pending], [va[c][1] for c in pending])
            if method == "bp":
                from gains.bp import BPConfig, train_bp_batched

                cfg = BPConfig(
                    max_epochs=opts["epochs"], optimizer=opts["bp_optimizer"], batch_size=opts["bp_batch"]
                )
                out = train_bp_batched(*args, cfg, seeds, on_epoch=cb)
            else:
                from gains.lm import LMConfig, train_lm_batched

                out = train_lm_batched(*args, LMConfig(max_epochs=opts["epochs"]), seeds, on_epoch=cb)
            bar.close()
        for c, seed, (net, lg) in zip(pending, seeds, out, strict=True):
            attempts[c] += 1
            m = metrics(_predictor(kind, net, norms[c]).evaluate_x, chans[c])
            if best[c] is None or m["mse_val"] < best[c]["metrics"]["mse_val"]:  # type: ignore[index]
                best[c] = {"net": net, "log": lg, "metrics": m, "seed": seed, "attempt": attempt + 1}
        pending = [c for c in pending if best[c]["metrics"]["nmse_val"] > opts["nmse_threshold"]]  # type: ignore[index]
        if not pending:
            break
    results = []
    for c, cd in enumerate(chans):
        b = best[c]
        assert b is not None
        lg = b["log"]
        row = {
            **b["metrics"],
            "epochs": lg.epochs,
            "seconds": lg.seconds,
            "stop_reason": lg.stop_reason,
            "attempts": attempts[c],
            "shipped_attempt": b["attempt"],
            "seed": b["seed"],
            "passed": bool(b["metrics"]["nmse_val"] <= opts["nmse_threshold"]),
            "floor_mse_test": binned_floor(cd, norms[c]),
            "history_train": lg.history_train,
            "history_val": lg.history_val,
            **dict(lg.extra.items()),
        }
        results.append({"channel": cd.channel, "net": b["net"], "norm": norms[c], "row": row})
    return {"set": set_name, "method": method, "results": results, "seconds": time.perf_counter() - t0}


def run_jobs(jobs: list[tuple[str, str, str, dict[str, Any]]], workers: int) -> list[dict[str, Any]]:
    """All jobs on ``workers`` processes (spawned, one torch thread each), longest first."""
    from tqdm import tqdm

    jobs = sorted(jobs, key=lambda j: -_COST[j[1]])
    out: list[dict[str, Any]] = []
    enabled = bool(jobs and jobs[0][3]["progress"])
    with tqdm(
        total=len(jobs), desc="training jobs", unit="job", position=0, disable=None if enabled else True
    ) as bar:
        if workers > 1 and len(jobs) > 1:
            with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
                for r in pool.imap_unordered(train_job, jobs):
                    out.append(r)
                    _log_job(r)
                    bar.update()
        else:
            for j in jobs:
                out.append(train_job(j))
                _log_job(out[-1])
                bar.update()
    return out


def _log_job(r: dict[str, Any]) -> None:
    log.info("%s %s: %.1f s", r["set"], r["method"], r["seconds"])
    for res in r["results"]:
        row = res["row"]
        log.info(
            "  %s %s %5s: %4d epochs (%s), attempts %d, RMSE train/val/test %.4g/%.4g/%.4g, NMSE test %.3f%s",
            r["set"],
            r["method"],
            res["channel"],
            row["epochs"],
            row["stop_reason"],
            row["attempts"],
            row["rmse_train"],
            row["rmse_val"],
            row["rmse_test"],
            row["nmse_test"],
            "" if row["passed"] else "  (MISSED threshold)",
        )


# ----------------------------------------------------------------------------------------------
# export


def online_params(ch_law: dict[str, float], net: dict[str, Any], norm: Normalisation) -> dict[str, Any]:
    """Online RBF parameters matched to the adaptive law it replaces (docs/gains.md).

    With k = η + ŵᵀφ and ŵ̇ = Γ(φ|s| − σ(ŵ − ŵ₀)): d(k − k₀)/dt = Γ|φ|²|s| − Γσ(k − k₀), which
    equals the law's k̄̇ = ζ2|s| − ζ1 k̄ for Γ = ζ2/⟨|φ|²⟩ and σ = ζ1/Γ (⟨·⟩: mean over the input
    square).  w_max = k_max − k_min; k_max of the law is the ceiling (a law without one, the
    thesis's: the largest k of the training data); ŵ₀ from :func:`gains.rbf.online_warm_start`
    on a 41×41 grid.
    """
    from gains.rbf import online_warm_start

    rbf = RBF(net["centres"], net["width"], net["weights"], net["bias"])
    g = np.linspace(-1, 1, 41)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    phi2 = float(np.mean(np.sum(rbf.features(grid) ** 2, axis=1)))
    k_max = ch_law["k_max"] if np.isfinite(ch_law["k_max"]) else norm.k_max
    gamma = max(ch_law["zeta2"], 1e-12) / phi2
    w_max = max(k_max - ch_law["k_min"], 1e-6)
    k_off = norm.outputs(rbf(grid))
    w0 = online_warm_start(net["centres"], net["width"], k_off, grid, norm.k_min, w_max)
    return {
        "gamma": gamma,
        "sigma": max(ch_law["zeta1"], 1e-3) / gamma,
        "w_max": w_max,
        "k_max": k_max,
        "w0": w0,
    }


def export_method(method: str, results: list[dict[str, Any]], out: Path) -> None:
    from gains import export

    if method == "rbf":
        export.save_rbf(
            out / "rbf.npz", {r["channel"]: (r["net"], r["norm"], r["net"]["online"]) for r in results}
        )
    else:
        export.save_mlp(out / f"{method}.npz", method, {r["channel"]: (r["net"], r["norm"]) for r in results})


def small_check_config(cfg: ds_mod.DataConfig) -> ds_mod.DataConfig:
    """The tiny regenerated data set whose test-split metrics the report records (tests redo it):
    the set's own flights, 2000 samples, about 5000 control steps of flight."""
    return replace(cfg, samples=2000, flight_duration=min(10.0, 5000.0 / cfg.rate), workers=1)


def check_metrics(out: Path, method: str, data: ds_mod.Dataset) -> dict[str, float]:
    """Test MSE of the *exported* weights (numpy path) on ``data``'s test split, per channel."""
    from quadlink.control.networks import load_gains

    gains = load_gains(method, out / f"{method}.npz")
    res = {}
    for g in gains:
        X, y = data.channels[g.channel].split("test")
        err = g.evaluate(X[:, 0], X[:, 1]) - y
        res[g.channel] = float(np.mean(err * err))
    return res


def file_hashes(out: Path) -> dict[str, str]:
    """SHA-256 of every weights/check file in ``out`` (the report is checked against them)."""
    names = [f"{m}.npz" for m in METHOD_ORDER] + ["check_split.npz"]
    return {n: hashlib.sha256((out / n).read_bytes()).hexdigest() for n in names if (out / n).is_file()}


# ----------------------------------------------------------------------------------------------
# command line


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # the workers' numpy/torch: one thread each, the pool has the cores
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    try:
        return _main(args, argv)
    except (UsageError, ValueError, OSError, RuntimeError) as exc:
        print(f"quadlink train: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, UsageError) else 1


def _check_args(args: argparse.Namespace, samples: int, epochs: int) -> None:
    bad = []
    if samples < 20:
        bad.append("--samples >= 20")
    if epochs < 1:
        bad.append("--epochs >= 1")
    if args.workers < 1:
        bad.append("--workers >= 1")
    if args.max_attempts < 1:
        bad.append("--max-attempts >= 1")
    if args.bp_batch is not None and args.bp_batch < 1:
        bad.append("--bp-batch >= 1")
    if not args.nmse_threshold > 0:
        bad.append("--nmse-threshold > 0")
    if args.flight_duration is not None and not args.flight_duration > 0:
        bad.append("--flight-duration > 0")
    if bad:
        raise UsageError("need " + ", ".join(bad))
    if args.set == "all" and (args.data is not None or args.data_out is not None):
        raise UsageError("--data and --data-out name one data set: give --set digital or --set thesis")
    if args.data is not None and not args.data.is_file():
        raise UsageError(f"data set not found: {args.data}")


def _main(args: argparse.Namespace, argv: list[str] | None) -> int:
    from gains import export

    t0 = time.perf_counter()
    progress = not args.no_progress
    samples = args.samples if args.samples is not None else (20000 if args.quick else 1_000_000)
    epochs = args.epochs if args.epochs is not None else (100 if args.quick else 1000)
    _check_args(args, samples, epochs)
    sets = list(ds_mod.SETS) if args.set == "all" else [args.set]
    methods = list(METHOD_ORDER) if args.method == "all" else [args.method]
    root: Path = args.out or (DATA_DIR / "quick" if args.quick else DEFAULT_OUT)
    command = "quadlink train " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    prov = export.provenance(command)
    # 1. data (all sets' flights in one pool)
    overrides: dict[str, Any] = {"samples": samples, "seed": args.seed, "source": args.source}
    overrides["workers"] = args.workers
    if args.flight_duration is not None:
        overrides["flight_duration"] = args.flight_duration
    cfgs = {s: ds_mod.set_config(s, **overrides) for s in sets}
    paths: dict[str, Path] = {}
    datasets: dict[str, ds_mod.Dataset] = {}
    if args.data is not None:
        datasets[sets[0]] = ds_mod.load(args.data)
        paths[sets[0]] = args.data
    else:
        log.info(
            "generating data: %s", ", ".join(f"{s}: {c.samples} samples/channel" for s, c in cfgs.items())
        )
        datasets = ds_mod.generate_many(cfgs, progress=progress)
        for s, d in datasets.items():
            # with --out (or --quick) the data stay beside the weights: a run into another directory
            # (a test's, a user's experiment) never overwrites the data set in gains/data
            beside = args.quick or args.out is not None
            paths[s] = args.data_out or (root / s / "dataset.npz" if beside else data_path(s))
            ds_mod.save(d, paths[s])
    t_data = time.perf_counter() - t0
    # 2. training jobs
    opts = {
        "epochs": epochs,
        "seed": args.seed,
        "bp_optimizer": args.bp_optimizer,
        "bp_batch": args.bp_batch if args.bp_batch is not None else 256,
        "nmse_threshold": args.nmse_threshold,
        "max_attempts": args.max_attempts,
        "progress": progress,
    }
    jobs = [(s, m, str(paths[s]), opts) for s in sets for m in methods]
    t1 = time.perf_counter()
    done = run_jobs(jobs, args.workers)
    t_train = time.perf_counter() - t1
    # 3. export and reports, per set
    for s in sets:
        _write_set(
            s, root / s, datasets[s], paths[s], [r for r in done if r["set"] == s], methods, args, opts, prov
        )
    total = time.perf_counter() - t0
    for s in sets:
        rep_path = root / s / "report.json"
        rep = json.loads(rep_path.read_text())
        rep["provenance"].update(export.finish_provenance(total, t_data, t_train))
        export.write_report(root / s, rep)
    log.info(
        "wrote %s in %.1f s wall (data %.1f s, training %.1f s)",
        ", ".join(f"{root / s}/{{{','.join(methods)}}}.npz" for s in sets),
        total,
        t_data,
        t_train,
    )
    return 0


def _write_set(
    set_name: str,
    out: Path,
    data: ds_mod.Dataset,
    path: Path,
    done: list[dict[str, Any]],
    methods: list[str],
    args: argparse.Namespace,
    opts: dict[str, Any],
    prov: dict[str, Any],
) -> None:
    from gains import export

    out.mkdir(parents=True, exist_ok=True)
    report_path = out / "report.json"
    report: dict[str, Any] = {"methods": {}}
    if report_path.is_file() and len(methods) < len(METHOD_ORDER):
        report = json.loads(report_path.read_text())  # keep the other methods' sections
    cfg = ds_mod.config_from_meta(data.meta)
    small_cfg = small_check_config(cfg)
    small = ds_mod.generate(small_cfg, progress=False)
    check_split = {ch: data.channels[ch].split("test") for ch in CHANNELS}
    check_split = {ch: (X[:CHECK_N], y[:CHECK_N]) for ch, (X, y) in check_split.items()}
    check_ds = ds_mod.Dataset(
        {ch: ChannelData(ch, X, y, X, y, X, y, data.channels[ch].eta) for ch, (X, y) in check_split.items()}
    )
    export.save_check_split(out / "check_split.npz", check_split)
    for r in sorted(done, key=lambda r: METHOD_ORDER.index(r["method"])):
        method, results = r["method"], r["results"]
        export_method(method, results, out)
        notes = []
        missed = [x["channel"] for x in results if not x["row"]["passed"]]
        if missed:
            notes.append(
                f"channels {', '.join(missed)} missed the validation NMSE threshold {args.nmse_threshold} "
                f"after {args.max_attempts if method != 'rbf' else 1} attempt(s); best attempt shipped"
            )
        if method == "bp":
            notes.append(
                f"optimizer {args.bp_optimizer}: {BP_OPTIMIZER_NOTES[args.bp_optimizer](opts['bp_batch'])}"
            )
        report["methods"][method] = {
            "description": DESCRIPTIONS[method],
            "command": prov["command"],
            "options": {k: v for k, v in opts.items() if k != "progress"},
            "seconds": r["seconds"],
            "channels": {x["channel"]: x["row"] for x in results},
            "notes": notes,
            "check_split_mse": check_metrics(out, method, check_ds),
            "small_regen_test_mse": check_metrics(out, method, small),
        }
    # check_split.npz was rewritten from this data set: the methods kept from an earlier run must be
    # re-checked on it, or their logged check metrics would describe another split.
    for method, sec in report.get("methods", {}).items():
        if method not in methods and (out / f"{method}.npz").is_file():
            sec["check_split_mse"] = check_metrics(out, method, check_ds)
            sec["small_regen_test_mse"] = check_metrics(out, method, small)
    report.update(
        set=set_name,
        set_description=ds_mod.SET_DESCRIPTIONS.get(set_name, ""),
        command=prov["command"],
        provenance=prov,
        dataset={**{k: v for k, v in data.meta.items() if k != "flights"}, "path": str(path)},
        flights=data.meta.get("flights", []),
        nmse_threshold=args.nmse_threshold,
        max_attempts=args.max_attempts,
        small_regen_config=asdict(small_cfg),
        check_split={"file": "check_split.npz", "n_per_channel": CHECK_N},
    )
    report["files"] = file_hashes(out)
    export.write_report(out, report)


if __name__ == "__main__":
    sys.exit(main())
