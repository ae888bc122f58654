"""``quadlink train``: regenerate the data set and train/export the network gains (thesis Fig. 1.2).

    quadlink train --method bp|lm|rbf|all [--samples N] [--seed S] [--out DIR] [--quick]
                   [--data FILE] [--source inprocess|synthetic] [--workers W]
                   [--bp-optimizer sgd|gd|adam] [--bp-batch B]
                   [--nmse-threshold X] [--max-attempts A] [--no-progress]

For each method and channel: train, measure MSE/RMSE/NMSE on train/val/test (in k units, after the
flight clamp); if the validation NMSE misses the threshold, retrain with a new initialisation up to
``--max-attempts`` (RBF least squares is deterministic: one attempt), keep the best by validation
error and say so.  Writes ``{out}/{bp,lm,rbf}.npz``, ``check_split.npz``, ``report.json``,
``report.md``; the data set goes to ``--data-out`` (default ``gains/data/dataset.npz``, not
shipped) unless ``--data`` names one to reuse.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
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

DEFAULT_OUT = Path(__file__).resolve().parent / "weights"
DEFAULT_DATA = Path(__file__).resolve().parent / "data" / "dataset.npz"  # not shipped (gains/data/.gitignore)
DESCRIPTIONS = {
    "bp": "ABPSMC, 2-16-16-1 tanh, backpropagation gradient descent (Eq. 5.6)",
    "lm": "ALMSMC, 2-16-1 tanh, Levenberg-Marquardt (Eq. 5.26)",
    "rbf": "ARBFSMC, Gaussian RBF on a grid, least-squares output weights",
}
CHECK_N = 1000  # samples per channel in the shipped check split
BP_OPTIMIZER_NOTES = {
    "sgd": lambda b: f"plain mini-batch SGD, lr 0.001, batch {b}, shuffled each epoch, no momentum",
    "gd": lambda b: "plain full-batch gradient descent, lr 0.001 (one step per epoch)",
    "adam": lambda b: f"Adam, lr 0.001, batch {b} (variant, not the thesis's optimizer)",
}


class UsageError(ValueError):
    """A bad command-line value: reported as one line, exit code 2."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadlink train", description=__doc__.split("\n")[0])
    p.add_argument("--method", choices=("bp", "lm", "rbf", "all"), default="all")
    p.add_argument("--samples", type=int, default=None, help="samples per channel (default 1000000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="weights/report directory (default gains/weights; --quick: gains/data/quick)",
    )
    p.add_argument("--data", type=Path, default=None, help="reuse this dataset .npz instead of flying")
    p.add_argument("--data-out", type=Path, default=None, help="where a generated dataset is saved")
    p.add_argument("--source", choices=("inprocess", "synthetic"), default="inprocess")
    p.add_argument("--quick", action="store_true", help="small run: 20000 samples, 100 epochs")
    p.add_argument("--epochs", type=int, default=None, help="max epochs (default 1000; --quick 100)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--bp-optimizer",
        choices=("sgd", "gd", "adam"),
        default="sgd",
        help="sgd: plain mini-batch SGD (default, thesis); gd: full batch; adam: variant",
    )
    p.add_argument("--bp-batch", type=int, default=32, help="BP mini-batch size for sgd/adam (default 32)")
    p.add_argument("--nmse-threshold", type=float, default=0.5)
    p.add_argument("--max-attempts", type=int, default=3)
    p.add_argument("--flight-duration", type=float, default=None, help="seconds per data flight")
    p.add_argument("--no-progress", action="store_true")
    return p


# ----------------------------------------------------------------------------------------------
# one channel


def _predictor(kind: str, net: Any, norm: Normalisation) -> NetworkGain:
    if kind == "rbf":
        model = RBF(net["centres"], net["width"], net["weights"], net["bias"])
    else:
        model = MLP(tuple(net[0::2]), tuple(net[1::2]))
    return NetworkGain(model, norm)


def _epoch_printer(method: str, channel: str, opts: dict[str, Any]) -> Any:
    """A progress line on stderr every 10 epochs (workers print independently), or None."""
    if not opts.get("progress", False):
        return None

    def show(epoch: int, train_mse: float, val_mse: float) -> None:
        if epoch % 10 == 0:
            print(
                f"    {method} {channel:>5}: epoch {epoch}, normalised MSE train {train_mse:.4g} "
                f"val {val_mse:.4g}",
                file=sys.stderr,
                flush=True,
            )

    return show


def train_channel(job: tuple[str, ChannelData, dict[str, Any]]) -> dict[str, Any]:
    """Train one method on one channel with the retrain loop → result dict (runs in a worker)."""
    import torch

    torch.set_num_threads(1)
    method, cd, opts = job
    norm = fit_normalisation(cd)
    Xtr, ytr = normalised(cd, norm, "train")
    Xva, yva = normalised(cd, norm, "val")
    attempts = 1 if method == "rbf" else max(1, opts["max_attempts"])
    best: dict[str, Any] | None = None
    tried = 0
    for attempt in range(attempts):
        tried += 1
        seed = opts["seed"] * 1000 + CHANNELS.index(cd.channel) * 10 + attempt
        if method == "bp":
            from gains.bp import BPConfig, train_bp

            cfg = BPConfig(
                max_epochs=opts["epochs"], optimizer=opts["bp_optimizer"], batch_size=opts["bp_batch"]
            )
            net, log = train_bp(
                Xtr, ytr, Xva, yva, cfg, seed, on_epoch=_epoch_printer(method, cd.channel, opts)
            )
        elif method == "lm":
            from gains.lm import LMConfig, train_lm

            lm_cfg = LMConfig(max_epochs=opts["epochs"])
            net, log = train_lm(
                Xtr, ytr, Xva, yva, lm_cfg, seed, on_epoch=_epoch_printer(method, cd.channel, opts)
            )
        else:
            from gains.rbf import RBFConfig, train_rbf

            net, log = train_rbf(Xtr, ytr, Xva, yva, RBFConfig())
        m = metrics(_predictor("rbf" if method == "rbf" else "mlp", net, norm).evaluate_x, cd)
        res = {"net": net, "norm": norm, "log": log, "metrics": m, "seed": seed}
        if best is None or m["mse_val"] < best["metrics"]["mse_val"]:
            best = res
        if m["nmse_val"] <= opts["nmse_threshold"]:
            break
    assert best is not None
    log = best["log"]
    row = {
        **best["metrics"],
        "epochs": log.epochs,
        "seconds": log.seconds,
        "stop_reason": log.stop_reason,
        "attempts": tried,
        "seed": best["seed"],
        "passed": bool(best["metrics"]["nmse_val"] <= opts["nmse_threshold"]),
        "floor_mse_test": binned_floor(cd, norm),
        "history_train": log.history_train,
        "history_val": log.history_val,
        **{k: v for k, v in log.extra.items()},
    }
    return {"channel": cd.channel, "net": best["net"], "norm": norm, "row": row}


# ----------------------------------------------------------------------------------------------
# orchestration


def online_params(ch_law: dict[str, float], net: dict[str, Any], norm: Normalisation) -> dict[str, Any]:
    """Online RBF parameters matched to the adaptive law it replaces (docs/gains.md).

    With k = η + ŵᵀφ and ŵ̇ = Γ(φ|s| − σ(ŵ − ŵ₀)): d(k − k₀)/dt = Γ|φ|²|s| − Γσ(k − k₀), which
    equals the law's k̄̇ = ζ2|s| − ζ1 k̄ for Γ = ζ2/⟨|φ|²⟩ and σ = ζ1/Γ (⟨·⟩: mean over the input
    square).  w_max = k_max − k_min; k_max of the law is the ceiling; ŵ₀ from
    :func:`gains.rbf.online_warm_start` on a 41×41 grid.
    """
    from gains.rbf import online_warm_start

    rbf = RBF(net["centres"], net["width"], net["weights"], net["bias"])
    g = np.linspace(-1, 1, 41)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    phi2 = float(np.mean(np.sum(rbf.features(grid) ** 2, axis=1)))
    k_max = ch_law["k_max"]
    gamma = ch_law["zeta2"] / phi2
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


def run_method(
    method: str, data: ds_mod.Dataset, opts: dict[str, Any], progress: bool
) -> list[dict[str, Any]]:
    jobs = [(method, data.channels[ch], opts) for ch in CHANNELS]
    results: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def show(r: dict[str, Any]) -> None:
        row = r["row"]
        if progress:
            print(
                f"  {method} {r['channel']:>5}: {row['epochs']:4d} epochs ({row['stop_reason']}), "
                f"{row['seconds']:6.1f} s, attempts {row['attempts']}, RMSE train/val/test "
                f"{row['rmse_train']:.4g}/{row['rmse_val']:.4g}/{row['rmse_test']:.4g}, NMSE test "
                f"{row['nmse_test']:.3f}{'' if row['passed'] else '  (MISSED threshold)'}",
                file=sys.stderr,
                flush=True,
            )

    if opts["workers"] > 1:
        with mp.get_context("spawn").Pool(opts["workers"]) as pool:
            for r in pool.imap_unordered(train_channel, jobs):
                results.append(r)
                show(r)
    else:
        for j in jobs:
            r = train_channel(j)
            results.append(r)
            show(r)
    if progress:
        print(f"  {method}: done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return sorted(results, key=lambda r: CHANNELS.index(r["channel"]))


def export_method(method: str, results: list[dict[str, Any]], data: ds_mod.Dataset, out: Path) -> None:
    from gains import export

    if method == "rbf":
        law = data.meta["law"]
        export.save_rbf(
            out / "rbf.npz",
            {
                r["channel"]: (
                    r["net"],
                    r["norm"],
                    online_params(law[CHANNELS.index(r["channel"])], r["net"], r["norm"]),
                )
                for r in results
            },
        )
    else:
        export.save_mlp(out / f"{method}.npz", method, {r["channel"]: (r["net"], r["norm"]) for r in results})


def small_check_config(seed: int, source: str) -> ds_mod.DataConfig:
    """The tiny regenerated data set whose test-split metrics the report records (tests redo it)."""
    return ds_mod.DataConfig(samples=2000, seed=seed, source=source, flight_duration=10.0, workers=1)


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


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return _main(args, argv)
    except (UsageError, ValueError, OSError, RuntimeError) as exc:
        print(f"quadlink train: error: {exc}", file=sys.stderr)
        return 2 if isinstance(exc, UsageError) else 1


def _main(args: argparse.Namespace, argv: list[str] | None) -> int:
    progress = not args.no_progress
    samples = args.samples if args.samples is not None else (20000 if args.quick else 1_000_000)
    epochs = args.epochs if args.epochs is not None else (100 if args.quick else 1000)
    if (
        samples < 20
        or epochs < 1
        or args.workers < 1
        or args.max_attempts < 1
        or args.bp_batch < 1
        or not args.nmse_threshold > 0
    ):
        raise UsageError(
            "--samples >= 20, --epochs >= 1, --workers >= 1, --max-attempts >= 1, --bp-batch >= 1, "
            "threshold > 0"
        )
    # --quick never overwrites the shipped weights unless --out says so
    out: Path = args.out or (DEFAULT_DATA.parent / "quick" if args.quick else DEFAULT_OUT)
    if args.data_out is None:
        args.data_out = out / "dataset.npz" if args.quick else DEFAULT_DATA
    methods = ["bp", "lm", "rbf"] if args.method == "all" else [args.method]
    command = "quadlink train " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    t0 = time.perf_counter()
    if args.data is not None:
        if not args.data.is_file():
            raise UsageError(f"dataset not found: {args.data}")
        data = ds_mod.load(args.data)
        data_path = args.data
    else:
        cfg = ds_mod.DataConfig(samples=samples, seed=args.seed, source=args.source, workers=args.workers)
        if args.flight_duration is not None:
            cfg = replace(cfg, flight_duration=args.flight_duration)
        if progress:
            print(f"generating data: {cfg.samples} samples/channel, source {cfg.source}", file=sys.stderr)
        data = ds_mod.generate(cfg, progress=progress)
        data_path = args.data_out
        ds_mod.save(data, data_path)
    opts = {
        "epochs": epochs,
        "seed": args.seed,
        "bp_optimizer": args.bp_optimizer,
        "bp_batch": args.bp_batch,
        "nmse_threshold": args.nmse_threshold,
        "max_attempts": args.max_attempts,
        "workers": args.workers,
        "progress": progress,
    }
    report_path = out / "report.json"
    report: dict[str, Any] = {"methods": {}}
    if report_path.is_file() and len(methods) < 3:
        import json

        report = json.loads(report_path.read_text())  # keep the other methods' sections
        for sec in report.get("methods", {}).values():  # older reports: one command for all
            sec.setdefault("command", report.get("command", ""))
            sec.setdefault("options", report.get("options", {}))
    small_cfg = small_check_config(int(data.meta["config"]["seed"]), data.meta["config"]["source"])
    small = ds_mod.generate(small_cfg, progress=False)
    check_split = {ch: data.channels[ch].split("test") for ch in CHANNELS}
    check_split = {ch: (X[:CHECK_N], y[:CHECK_N]) for ch, (X, y) in check_split.items()}
    check_ds = ds_mod.Dataset(
        {ch: ChannelData(ch, X, y, X, y, X, y, data.channels[ch].eta) for ch, (X, y) in check_split.items()}
    )
    from gains import export

    export.save_check_split(out / "check_split.npz", check_split)
    for method in methods:
        if progress:
            print(f"training {method} ({DESCRIPTIONS[method]})", file=sys.stderr)
        results = run_method(method, data, opts, progress)
        export_method(method, results, data, out)
        notes = []
        missed = [r["channel"] for r in results if not r["row"]["passed"]]
        if missed:
            notes.append(
                f"channels {', '.join(missed)} missed the validation NMSE threshold {args.nmse_threshold} "
                f"after {args.max_attempts if method != 'rbf' else 1} attempt(s); best attempt shipped"
            )
        if method == "bp":
            notes.append(
                f"optimizer {args.bp_optimizer}: {BP_OPTIMIZER_NOTES[args.bp_optimizer](args.bp_batch)}"
            )
        report["methods"][method] = {
            "description": DESCRIPTIONS[method]
            + (" (Adam variant)" if method == "bp" and args.bp_optimizer == "adam" else ""),
            "command": command,
            "options": opts,
            "channels": {r["channel"]: r["row"] for r in results},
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
        command=command,
        dataset={**{k: v for k, v in data.meta.items() if k != "flights"}, "path": str(data_path)},
        flights=data.meta.get("flights", []),
        options=opts,
        nmse_threshold=args.nmse_threshold,
        max_attempts=args.max_attempts,
        small_regen_config=asdict(small_cfg),
        check_split={"file": "check_split.npz", "n_per_channel": CHECK_N},
        total_seconds=time.perf_counter() - t0,
    )
    export.write_report(out, report)
    if progress:
        print(
            f"wrote {out}/{{{','.join(methods)}}}.npz and report in {time.perf_counter() - t0:.1f} s",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
