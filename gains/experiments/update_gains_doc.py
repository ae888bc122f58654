"""Splice generated tables into docs/gains.md (between ``<!-- name:begin -->`` / ``<!-- name:end -->``).

    python -m gains.experiments.update_gains_doc [--doc docs/gains.md]

Blocks and their sources (each produced by the command named in the block):

* ``report``   ← quadlink/control/weights/{digital,thesis}/report.md (``quadlink train``, command inside)
* ``flight``   ← docs/figures/gains_in_flight.json (``python -m gains.experiments.gains_in_flight``)
* ``bpconv``   ← docs/figures/bp_convergence.json  (``python -m gains.experiments.bp_convergence``)
* ``bench``    ← docs/figures/bench_nets.json      (``python -m gains.bench_nets --json > ...``)
* ``mavlink``  ← docs/figures/nn_mavlink_flights.json (tests/test_gains_mavlink_flight.py, see there)

A missing source leaves its block saying so.  No number in these blocks is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FIG = ROOT / "docs" / "figures"


def _report() -> str:
    parts = []
    for s in ("digital", "thesis"):
        rel = f"quadlink/control/weights/{s}/report.md"
        p = ROOT / rel
        if not p.is_file():
            parts.append(f"_{rel} not found: run `quadlink train --set {s}`._")
            continue
        title, text = p.read_text().split("\n", 1)
        body = text.replace("\n## ", "\n##### ")
        parts.append(f"#### {title.lstrip('# ')}\n\nSource: `{rel}` (written by the training run).\n{body}")
    return "\n\n".join(parts)


def _flight() -> str:
    p = FIG / "gains_in_flight.json"
    if not p.is_file():
        return "_run `python -m gains.experiments.gains_in_flight`._"
    d = json.loads(p.read_text())
    if "_config" not in d:  # written by an older version of the experiment
        return f"_`{p.relative_to(ROOT)}` predates its experiment's current output: rerun its command._"
    cfg = d.pop("_config")
    lines = [
        f"Source: `python -m gains.experiments.gains_in_flight` (duration {cfg['duration']} s, disturbance "
        f"scale {cfg['dist_scale']}, seed {cfg['seed']}) → `docs/figures/gains_in_flight.json`.",
        "",
        "| controller | RMS e_x [m] | RMS e_y [m] | RMS e_z [m] | max e_x | max e_y | max e_z "
        "| mean k_1..k_6 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, s in d.items():
        r, m = s["rms_pos_err_xyz"], s["max_pos_err_xyz"]
        k = ", ".join(f"{v:.3g}" for v in s["mean_k"])
        lines.append(
            f"| {c} | {r[0]:.4f} | {r[1]:.4f} | {r[2]:.4f} | {m[0]:.4f} | {m[1]:.4f} | {m[2]:.4f} | {k} |"
        )
    return "\n".join(lines)


def _bpconv() -> str:
    p = FIG / "bp_convergence.json"
    if not p.is_file():
        return "_run `python -m gains.experiments.bp_convergence`._"
    d = json.loads(p.read_text())
    if "_config" not in d:  # written by an older version of the experiment
        return f"_`{p.relative_to(ROOT)}` predates its experiment's current output: rerun its command._"
    cfg = d.pop("_config")
    chans = list(next(iter(d.values()))["final_val_nmse"])
    lines = [
        f"Source: `python -m gains.experiments.bp_convergence` ({cfg['n']} training samples per channel, "
        f"{cfg['epochs']} epochs, full batch {cfg['gd_epochs']}) → `docs/figures/bp_convergence.json`.",
        "",
        "| run | epochs | CPU s / epoch (six channels) | "
        + " | ".join(f"val NMSE {c}" for c in chans)
        + " |",
        "|---|---|---|" + "---|" * len(chans),
    ]
    for label, r in d.items():
        cells = []
        for c in chans:
            v, stop = r["final_val_nmse"][c], r["stop"][c]
            cells.append(f"{v:.4f}" if stop != "diverged" and math.isfinite(v) else "diverged")
        lines.append(f"| {label} | {r['epochs']} | {r['cpu_s_per_epoch']:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _bench() -> str:
    p = FIG / "bench_nets.json"
    if not p.is_file():
        return "_run `python -m gains.bench_nets --json > docs/figures/bench_nets.json`._"
    d = json.loads(p.read_text())
    lines = [
        "Source: `python -m gains.bench_nets --json > docs/figures/bench_nets.json` (one run, this machine).",
        "",
        "| network | 6-channel gain evaluation, numpy [µs] | same in torch [µs] | torch / numpy |",
        "|---|---|---|---|",
    ]
    for m, v in d["gain_eval_us"].items():
        lines.append(f"| {m} | {v:.1f} | {d['torch_eval_us'][m]:.1f} | {d['torch_over_numpy'][m]:.2f} |")
    lines += ["", "| controller | one controller step [µs] |", "|---|---|"]
    lines += [f"| {n} | {v:.1f} |" for n, v in d["controller_step_us"].items()]
    if "bp6_epoch_s" in d:
        lines += [
            "",
            f"Training cost per epoch on {d['n_train']} samples per channel, {d['threads']} thread "
            "(wall seconds of the benchmark process):",
            "",
            "| trainer | one network [s] | six channels batched [s] | speed-up of batching |",
            "|---|---|---|---|",
            f"| BP, mini-batch {d['bp_batch']} | {d['bp_epoch_s']:.3f} | {d['bp6_epoch_s']:.3f} | "
            f"{d['bp_batched_speedup']:.2f} |",
            f"| LM ({d['lm_solves_per_epoch']:.1f} solves/epoch) | {d['lm_epoch_s']:.3f} | "
            f"{d['lm6_epoch_s']:.3f} | {d['lm_batched_speedup']:.2f} |",
            f"| BP full-batch GD | {d['bp_gd_epoch_s']:.3f} | — | — |",
        ]
    return "\n".join(lines)


def _mavlink() -> str:
    p = FIG / "nn_mavlink_flights.json"
    cmd = (
        "QUADLINK_NN_FLIGHT_TABLE=docs/figures/nn_mavlink_flights.json "
        "python -m pytest tests/test_gains_mavlink_flight.py -q"
    )
    if not p.is_file():
        return f"_run `{cmd}`._"
    d = json.loads(p.read_text())
    if "_config" not in d:  # written by an older version of the experiment
        return f"_`{p.relative_to(ROOT)}` predates its experiment's current output: rerun its command._"
    cfg = d.pop("_config")
    lines = [
        f"Source: `{cmd}` (thesis trajectory 0-{cfg['duration']:g} s, lockstep, seed {cfg['seed']}) "
        "→ `docs/figures/nn_mavlink_flights.json`.",
        "",
        "| disturbance | controller | RMSE x [m] | RMSE y [m] | RMSE z [m] | x / ASMC | y / ASMC | z / ASMC "
        f"| ≤ {cfg['tolerance']} × ASMC |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for dist, rows in d.items():
        ref = rows["asmc"]
        for c, r in rows.items():
            ratio = [r[a] / ref[a] for a in ("x", "y", "z")]
            ok = "—" if c == "asmc" else ("yes" if max(ratio) <= cfg["tolerance"] else "NO")
            lines.append(
                f"| {dist} | {c} | {r['x']:.2e} | {r['y']:.2e} | {r['z']:.2e} | "
                + " | ".join(f"{v:.3f}" for v in ratio)
                + f" | {ok} |"
            )
    return "\n".join(lines)


BLOCKS = {
    "report": _report,
    "flight": _flight,
    "bpconv": _bpconv,
    "bench": _bench,
    "mavlink": _mavlink,
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--doc", type=Path, default=ROOT / "docs" / "gains.md")
    args = ap.parse_args(argv)
    text = args.doc.read_text()
    for name, fn in BLOCKS.items():
        pat = re.compile(rf"(<!-- {name}:begin -->\n).*?(<!-- {name}:end -->)", re.S)
        text, n = pat.subn(lambda m, fn=fn: m.group(1) + fn() + "\n" + m.group(2), text)
        print(f"{name}: {'updated' if n else 'no block'}")
    args.doc.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
