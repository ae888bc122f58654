"""Discrete-time stability condition of the presets: ``python -m quadlink.control.stability [T]``.

Prints T·(μ_i + k_i/ε_i) per channel (k_i: SMC's fixed gain, the thesis law's lower bound η, the
tracking law's upper bound k_max) for a control period T [s] (default 0.004 s, 250 Hz).
See docs/thesis.md, "Discrete-time stability".
"""

from __future__ import annotations

import math
import sys

from quadlink.control.params import CHANNELS, PRESET_NAMES, discrete_pole_products, get_preset


def stability_table(period: float) -> str:
    """Text table of T·(μ + k_max/ε) per preset, controller family and channel at period T [s]."""
    lines = [f"T·(mu + k_max/eps) at T = {period:g} s  (stable < 2, no ringing < 1)"]
    lines.append(f"{'preset/controller':34s}" + "".join(f"{c:>10s}" for c in CHANNELS))
    for name in PRESET_NAMES:
        p = get_preset(name)
        rows = {
            "smc": (p.smc, p.k_smc),
            "asmc law=thesis (k=eta)": (p.asmc, (p.thesis_law.eta,) * 6),
            "asmc law=tracking": (p.asmc, tuple(q.k_max for q in p.tracking_law)),
        }
        for label, (ch, k) in rows.items():
            prods = discrete_pole_products(ch, k, period)
            lines.append(f"{name + '/' + label:34s}" + "".join(f"{v:10.3g}" for v in prods))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    try:
        period = float(args[0]) if args else 0.004
        if not (math.isfinite(period) and period > 0):
            raise ValueError
    except ValueError:
        print(f"error: control period must be a number > 0 [s], got {args[0]!r}", file=sys.stderr)
        return 2
    print(stability_table(period))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
