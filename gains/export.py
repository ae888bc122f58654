"""Weights → small ``.npz`` (read on the flight side by numpy alone) and the training report.

File layout of ``{method}.npz`` (format_version 1; every entry a plain numeric/str array, so
``np.load(..., allow_pickle=False)`` reads it):

    format_version, method, kind ("mlp" | "rbf"), channels
    {ch}__in_lo, {ch}__in_hi (2,)     training range of (e, ė); inputs are clipped to it
    {ch}__out_lo, {ch}__out_hi        range of k used for the output scaling
    {ch}__k_min, {ch}__k_max          clamp of k (k_min = η of the adaptive law)
    mlp: {ch}__n_layers, {ch}__W{i} (out, in), {ch}__b{i} (out,)
    rbf: {ch}__centres (M, 2), {ch}__width, {ch}__weights (M,), {ch}__bias,
         {ch}__online_gamma, {ch}__online_sigma, {ch}__online_w_max, {ch}__online_k_max,
         {ch}__online_w0 (M,)

The report (``report.json`` + a Markdown table ``report.md``) is written by :func:`write_report`.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from gains.compare_provenance import cpu_name
from quadlink.control.networks import CHANNELS, FORMAT_VERSION, METHODS, Normalisation


def _norm_arrays(ch: str, norm: Normalisation) -> dict[str, np.ndarray]:
    p = f"{ch}__"
    return {
        p + "in_lo": np.asarray(norm.in_lo, dtype=np.float64),
        p + "in_hi": np.asarray(norm.in_hi, dtype=np.float64),
        p + "out_lo": np.float64(norm.out_lo),
        p + "out_hi": np.float64(norm.out_hi),
        p + "k_min": np.float64(norm.k_min),
        p + "k_max": np.float64(norm.k_max),
    }


def save_mlp(path: Path, method: str, nets: Mapping[str, tuple[list[np.ndarray], Normalisation]]) -> None:
    """nets: {channel: ([W0, b0, W1, b1, ...], normalisation)} for all six channels."""
    arrays: dict[str, Any] = {
        "format_version": np.int64(FORMAT_VERSION),
        "method": np.str_(method),
        "kind": np.str_("mlp"),
        "channels": np.array(CHANNELS),
    }
    for ch in CHANNELS:
        layers, norm = nets[ch]
        arrays.update(_norm_arrays(ch, norm))
        arrays[f"{ch}__n_layers"] = np.int64(len(layers) // 2)
        for i in range(len(layers) // 2):
            arrays[f"{ch}__W{i}"] = np.asarray(layers[2 * i], dtype=np.float64)
            arrays[f"{ch}__b{i}"] = np.asarray(layers[2 * i + 1], dtype=np.float64).reshape(-1)
    _save(path, arrays)


def save_rbf(path: Path, nets: Mapping[str, tuple[dict[str, Any], Normalisation, dict[str, float]]]) -> None:
    """nets: {channel: ({centres, width, weights, bias}, normalisation, online params)}."""
    arrays: dict[str, Any] = {
        "format_version": np.int64(FORMAT_VERSION),
        "method": np.str_("rbf"),
        "kind": np.str_("rbf"),
        "channels": np.array(CHANNELS),
    }
    for ch in CHANNELS:
        net, norm, online = nets[ch]
        arrays.update(_norm_arrays(ch, norm))
        arrays[f"{ch}__centres"] = np.asarray(net["centres"], dtype=np.float64)
        arrays[f"{ch}__width"] = np.float64(net["width"])
        arrays[f"{ch}__weights"] = np.asarray(net["weights"], dtype=np.float64)
        arrays[f"{ch}__bias"] = np.float64(net["bias"])
        for key in ("gamma", "sigma", "w_max", "k_max"):
            arrays[f"{ch}__online_{key}"] = np.float64(online[key])
        arrays[f"{ch}__online_w0"] = np.asarray(online["w0"], dtype=np.float64)
    _save(path, arrays)


def _save(path: Path, arrays: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def save_check_split(path: Path, splits: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """A small deterministic sample of each channel's test split: {ch}__X (n, 2), {ch}__y (n,)."""
    arrays: dict[str, Any] = {}
    for ch, (X, y) in splits.items():
        arrays[f"{ch}__X"] = np.asarray(X, dtype=np.float64)
        arrays[f"{ch}__y"] = np.asarray(y, dtype=np.float64)
    _save(path, arrays)


def _git(*args: str) -> str:
    root = Path(__file__).resolve().parents[1]
    try:
        res = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return res.stdout.strip() if res.returncode == 0 else ""


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def _load() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def provenance(command: str) -> dict[str, Any]:
    """What produced a training report: git commit (and whether the tree had changes), command,
    package versions, machine, start time and load average (1, 5, 15 min)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "git_commit": _git("rev-parse", "HEAD") or "unknown",
        "git_dirty": bool(status),
        "command": command,
        "versions": {
            "python": platform.python_version(),
            **{d: _version(d) for d in ("numpy", "torch", "pymavlink", "quadlink")},
        },
        "machine": {
            "platform": platform.platform(),
            "cpu": cpu_name(),
            "cpus": os.cpu_count(),
        },
        "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "load_average_start": _load(),
    }


def finish_provenance(total: float, data: float, training: float) -> dict[str, Any]:
    """The end of a run: wall times [s] and the load average at the end."""
    return {
        "wall_seconds": round(total, 1),
        "data_seconds": round(data, 1),
        "training_seconds": round(training, 1),
        "load_average_end": _load(),
    }


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def write_report(out_dir: Path, report: dict[str, Any]) -> None:
    """report.json (everything) and report.md (header and the per-channel table of every method)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
    prov = report.get("provenance", {})
    ds = report.get("dataset", {})
    cfg = ds.get("config", {})
    v = prov.get("versions", {})
    mach = prov.get("machine", {})
    walls = ", ".join(
        f"{k.replace('_seconds', '')} {prov[k]:.0f} s"
        for k in ("wall_seconds", "data_seconds", "training_seconds")
        if k in prov
    )
    wn = "the preset's" if cfg.get("cmd_filter_wn") is None else f"{cfg['cmd_filter_wn']} rad/s"
    commit = str(prov.get("git_commit", "?"))[:12]
    lines = [
        f"# Training report: weight set `{report.get('set', '?')}`",
        "",
        f"Set `{report.get('set', '?')}`: networks trained on {report.get('set_description', '')}.",
        "",
        f"Data: {ds.get('summary', '')}; law parameters per channel in `report.json` (`dataset.law`); "
        f"controller input clamp: {ds.get('input_clamp', '?')} (fraction of saturated control steps "
        f"{ds.get('saturated_fraction', float('nan')):.3g}); command filter "
        f"{wn}.",
        "",
        f"Command: `{prov.get('command', report.get('command', ''))}` at git `{commit}`"
        f"{' (with uncommitted changes)' if prov.get('git_dirty') else ''}, {prov.get('started_utc', '')}; "
        f"python {v.get('python', '?')}, numpy {v.get('numpy', '?')}, torch {v.get('torch', '?')}, "
        f"pymavlink {v.get('pymavlink', '?')}; {mach.get('cpu', '?')} × {mach.get('cpus', '?')}, "
        f"{mach.get('platform', '')}; load average {prov.get('load_average_start', [])} at the start, "
        f"{prov.get('load_average_end', [])} at the end; wall time: {walls or '?'}.",
        "",
        f"Threshold: a channel passes when its validation NMSE (MSE / variance of k) ≤ "
        f"{report.get('nmse_threshold')}, else it is retrained with a new initialisation, up to "
        f"{report.get('max_attempts')} attempts (the best attempt by validation error is kept).",
        "",
        "Errors in the gain's units (m/s² for x, y, z; rad/s² for φ, θ, ψ), after the flight-side clamp. "
        "`stop`: why training ended (`max_fail`: 6 epochs without a better validation error; `min_grad`: "
        "gradient norm of the MSE < 1e-6; `mu_max`: LM found no descent step up to μ = 1e10; "
        "`least_squares`: RBF's exact solve); `best`: the epoch whose weights ship. "
        "`binned ref.` = test MSE of a 48×48 binned conditional mean of the training k given (e, ė): "
        "a nonparametric reference for how much of k (e, ė) explains at all (k also depends on the "
        "law's history); a smooth fit can beat it.",
        "",
    ]
    methods = sorted(report["methods"], key=lambda m: METHODS.index(m) if m in METHODS else len(METHODS))
    for method in methods:
        res = report["methods"][method]
        lines += [f"## {method}: {res.get('description', '')}", ""]
        opts = res.get("options", {})
        if res.get("command"):
            lines += [
                f"Command: `{res['command']}` (max epochs {opts.get('epochs')}, max attempts "
                f"{opts.get('max_attempts')}, seed {opts.get('seed')}); six channels trained together in "
                f"{res.get('seconds', float('nan')):.0f} s.",
                "",
            ]
        lines.append(
            "| channel | epochs | stop | best | attempts | MSE train | MSE val | MSE test | "
            "RMSE test | NMSE test | binned ref. | pass |"
        )
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for ch in sorted(
            res["channels"], key=lambda c: CHANNELS.index(c) if c in CHANNELS else len(CHANNELS)
        ):
            r = res["channels"][ch]
            lines.append(
                f"| {ch} | {r['epochs']} | {r['stop_reason']} | {r.get('best_epoch', '—')} | "
                f"{r['attempts']} | "
                f"{_fmt(r['mse_train'])} | {_fmt(r['mse_val'])} | {_fmt(r['mse_test'])} | "
                f"{_fmt(r['rmse_test'])} | {_fmt(r['nmse_test'])} | {_fmt(r['floor_mse_test'])} | "
                f"{'yes' if r['passed'] else 'NO'} |"
            )
        if res.get("notes"):
            lines += ["", *[f"* {n}" for n in res["notes"]]]
        lines.append("")
    (out_dir / "report.md").write_text("\n".join(lines))
