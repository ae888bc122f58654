"""Benchmark of the network gains: flight-side numpy cost vs torch, and training cost per epoch.

    python -m gains.bench_nets [--n-train 700000] [--repeat 2000] [--no-training]

:func:`bench_networks` returns (and ``main`` prints), measured in one run on this machine:

* ``gain_eval_us[method]``: one 6-channel gain evaluation (the six ``NetworkGain.update`` calls
  of a control step) with the shipped weights, numpy — and ``torch_eval_us[method]`` for the same
  networks evaluated through torch (float64, ``torch.no_grad``, one sample), and their ratio;
* ``controller_step_us[name]``: one full ``CascadeController.update`` for smc, asmc, abpsmc,
  almsmc, arbfsmc, arbfsmc-online;
* training cost on ``n_train`` samples per channel, one thread, the shipped trainers: ``bp_epoch_s``
  (one mini-batch epoch of one network), ``bp6_epoch_s`` (one epoch of the six channels as one
  batched model) and ``bp_batched_speedup`` = 6 × bp_epoch_s / bp6_epoch_s; the same for LM
  (``lm_epoch_s``, ``lm6_epoch_s``, ``lm_batched_speedup``; one LM epoch = normal equations + the
  trial solves and evaluations); ``bp_gd_epoch_s`` (full-batch GD, one network).  Wall seconds of
  this process, so a loaded machine inflates them; the ratios are measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np


def time_us_rounds(
    fns: dict[str, Any], repeat: int, rounds: int = 3, warm_up: bool = True
) -> dict[str, float]:
    """Best mean call time [µs] of each function of ``fns`` over ``rounds`` rounds of ``repeat``
    calls, the functions taking turns within each round: a slow spell of a shared machine (seconds
    long) then falls on every function's rounds alike, not on all of one function's.  With
    ``warm_up`` each function is called once first."""
    if warm_up:
        for fn in fns.values():
            fn()
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(repeat):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / repeat)
    return {name: b * 1e6 for name, b in best.items()}


def time_us(fn: Any, repeat: int) -> float:
    """Best of 3 mean call times [µs] of ``fn`` (:func:`time_us_rounds` of one function)."""
    return time_us_rounds({"fn": fn}, repeat)["fn"]


def _torch_nets(method: str) -> list[Any]:
    import torch

    from gains.bp import mlp_forward
    from quadlink.control.networks import RBF, load_networks

    fns = []
    for net, norm in load_networks(method).values():
        lo, hi = torch.as_tensor(norm.in_lo), torch.as_tensor(norm.in_hi)
        if isinstance(net, RBF):
            c = torch.as_tensor(net.centres)
            w, b, width = torch.as_tensor(net.weights), net.bias, net.width

            def core(xn: Any, c: Any = c, w: Any = w, b: float = b, width: float = width) -> Any:
                return torch.exp(-0.5 * torch.sum((xn - c) ** 2, dim=1) / width**2) @ w + b
        else:
            params = [torch.as_tensor(a) for pair in zip(net.weights, net.biases, strict=True) for a in pair]

            def core(xn: Any, params: list[Any] = params) -> Any:
                return mlp_forward(params, xn[None, :])[0]

        def fn(x: Any, lo: Any = lo, hi: Any = hi, core: Any = core, norm: Any = norm) -> float:
            xn = 2.0 * (torch.clamp(x, lo, hi) - lo) / (hi - lo) - 1.0
            y = core(xn)
            k = norm.out_lo + (y + 1.0) * 0.5 * (norm.out_hi - norm.out_lo)
            return float(torch.clamp(k, norm.k_min, norm.k_max))

        fns.append(fn)
    return fns


def bench_networks(n_train: int = 700_000, repeat: int = 2000, training: bool = True) -> dict[str, Any]:
    """See the module docstring.  Uses the shipped weights (gains/weights)."""
    import torch

    torch.set_num_threads(1)
    from gains.inprocess import simulate  # noqa: F401  (same import cost for every controller)
    from quadlink.control import make_controller
    from quadlink.control.networks import METHODS, load_gains
    from quadlink.model import NominalModel
    from quadlink.reference import make_reference

    out: dict[str, Any] = {"gain_eval_us": {}, "torch_eval_us": {}, "torch_over_numpy": {}}
    e, ed = 0.05, -0.1
    for m in METHODS:
        gains = load_gains(m)
        out["gain_eval_us"][m] = time_us(
            lambda gains=gains: [g.update(0.0, 0.004, e, ed, 0.02, 1.0) for g in gains], repeat
        )
        tfns = _torch_nets(m)
        x = torch.tensor([e, ed], dtype=torch.float64)
        with torch.no_grad():
            out["torch_eval_us"][m] = time_us(lambda tfns=tfns, x=x: [f(x) for f in tfns], repeat)
        np_k = [g.update(0.0, 0.004, e, ed, 0.02, 1.0) for g in gains]
        with torch.no_grad():
            t_k = [f(x) for f in tfns]
        out.setdefault("max_abs_diff_numpy_torch", {})[m] = float(np.max(np.abs(np.subtract(np_k, t_k))))
        out["torch_over_numpy"][m] = out["torch_eval_us"][m] / out["gain_eval_us"][m]
    model = NominalModel()
    ref = make_reference("thesis")
    r = ref.sample(30.0)
    state = np.zeros(12)
    state[[0, 2, 4]] = r.pos + 0.05
    out["controller_step_us"] = {}
    for name in ("smc", "asmc", "abpsmc", "almsmc", "arbfsmc", "arbfsmc-online"):
        ctrl = make_controller(name, model)
        t = [30.0]

        def step(ctrl: Any = ctrl, t: list[float] = t) -> None:
            t[0] += 0.004
            ctrl.update(t[0], state, r)

        out["controller_step_us"][name] = time_us(step, max(repeat // 4, 50))
    if training:
        out.update(_bench_training(n_train))
    return out


def _bench_training(n: int) -> dict[str, Any]:
    import torch

    from gains.bp import BPConfig, train_bp_batched
    from gains.lm import LMConfig, train_lm_batched

    rng = np.random.default_rng(0)
    X = [rng.uniform(-1, 1, size=(n, 2)) for _ in range(6)]
    y = [np.tanh(2 * x[:, 0]) * np.cos(x[:, 1]) + 0.1 * rng.standard_normal(n) for x in X]
    Xv, yv = [x[: n // 5] for x in X], [t[: n // 5] for t in y]
    res: dict[str, Any] = {"n_train": n, "threads": torch.get_num_threads()}
    off = {"max_fail": 100, "plateau_window": 0}

    def epoch_s(fn: Any, cfg: Any, channels: int) -> tuple[float, Any]:
        out = fn(X[:channels], y[:channels], Xv[:channels], yv[:channels], cfg, list(range(channels)))
        lg = out[0][1]
        return lg.seconds / max(lg.epochs, 1), lg

    bp = BPConfig(max_epochs=1, **off)
    res["bp_batch"] = bp.batch_size
    res["bp_epoch_s"], _ = epoch_s(train_bp_batched, bp, 1)
    res["bp6_epoch_s"], _ = epoch_s(train_bp_batched, bp, 6)
    res["bp_batched_speedup"] = 6 * res["bp_epoch_s"] / res["bp6_epoch_s"]
    res["bp_gd_epoch_s"], _ = epoch_s(train_bp_batched, BPConfig(max_epochs=3, optimizer="gd", **off), 1)
    lm = LMConfig(max_epochs=2, **off)
    res["lm_epoch_s"], lg = epoch_s(train_lm_batched, lm, 1)
    res["lm_solves_per_epoch"] = float(lg.extra["solves"]) / max(lg.epochs, 1)
    res["lm6_epoch_s"], _ = epoch_s(train_lm_batched, lm, 6)
    res["lm_batched_speedup"] = 6 * res["lm_epoch_s"] / res["lm6_epoch_s"]
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gains.bench_nets", description=__doc__.split("\n")[0])
    p.add_argument("--n-train", type=int, default=700_000)
    p.add_argument("--repeat", type=int, default=2000)
    p.add_argument("--no-training", action="store_true")
    p.add_argument("--json", action="store_true", help="print the dict as JSON")
    a = p.parse_args(argv)
    if a.n_train < 100 or a.repeat < 10:
        print("bench_nets: error: --n-train >= 100 and --repeat >= 10", file=sys.stderr)
        return 2
    res = bench_networks(a.n_train, a.repeat, not a.no_training)
    if a.json:
        print(json.dumps(res, indent=1))
        return 0
    print("6-channel gain evaluation [µs]   numpy    torch   torch/numpy")
    for m in res["gain_eval_us"]:
        print(
            f"  {m:<28} {res['gain_eval_us'][m]:8.1f} {res['torch_eval_us'][m]:8.1f} "
            f"{res['torch_over_numpy'][m]:8.2f}"
        )
    print("controller step [µs]")
    for n, v in res["controller_step_us"].items():
        print(f"  {n:<28} {v:8.1f}")
    if "bp_epoch_s" in res:
        print(f"training epoch on {res['n_train']} samples/channel, {res['threads']} thread [s]:")
        for m in ("bp", "lm"):
            print(
                f"  {m.upper()}  one network {res[f'{m}_epoch_s']:.3f}, six channels batched "
                f"{res[f'{m}6_epoch_s']:.3f}, speed-up of batching {res[f'{m}_batched_speedup']:.2f}"
            )
        print(f"  BP full-batch GD, one network {res['bp_gd_epoch_s']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
