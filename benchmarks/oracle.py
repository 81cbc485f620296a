"""Oracle inference benchmark: the numpy forward pass the planner calls once per LG-RHP cycle.

    python -m benchmarks.oracle [--oracle PATH ...] [--out artifacts/bench/oracle.json] [--calls 1000]

PATH: a trained oracle (`oracle_<family>.json` or `.safetensors` from `train-oracle`). Without
one, a 4 x 256 ReLU network of the thesis's architecture (ch. 6.2.2) with random weights is timed (the time
does not depend on the weights' values). Reported per oracle, each call timed on its own
(perf_counter_ns), median / p90 of `--calls` calls after 100 warm-up calls:
    predict_single        OracleNetwork.predict on one (85,) input
    oracle_step           features.oracle_inputs + predict + local_objective_from_outputs: all the
                          oracle work of one cycle, from world-frame values to the world local objective
    predict_batch_per_row predict on (calls, 85) divided by calls (median of 20)
    torch_single          the same network in torch (float32, 1 thread, no_grad), for comparison
                          with the thesis's ~1 ms (TensorFlow)
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.common import stats, write_bench
from pipeline.oracle import features
from pipeline.oracle.network import OracleNetwork


def random_network(hidden=(256, 256, 256, 256), seed: int = 0) -> OracleNetwork:
    rng = np.random.default_rng(seed)
    sizes = [features.N_INPUTS, *hidden, features.N_OUTPUTS]
    W = [rng.normal(scale=np.sqrt(2.0 / a), size=(b, a)) for a, b in zip(sizes[:-1], sizes[1:])]
    b = [rng.normal(scale=0.01, size=n) for n in sizes[1:]]
    return OracleNetwork(W, b, np.zeros(sizes[0]), np.ones(sizes[0]), np.zeros(sizes[-1]), np.ones(sizes[-1]),
                         meta={"family": "random", "source": "random weights, the thesis's architecture"})


def _scene(rng) -> dict:
    """A plausible world-frame cycle (flat patches, the robot mid-terrain)."""
    def patch(x0, y0):
        return np.array([[x0 + 0.575, y0 + 1, 0], [x0, y0 + 1, 0], [x0, y0, 0], [x0 + 0.575, y0, 0.0]]).ravel()
    return {"x_init": np.r_[0.5, 0.0, 0.8, 0.15, 0.05, 0.0, 0.0, 0.0, 0.0] + 0.01 * rng.normal(size=9),
            "swing_side": "L", "swing_foot": np.array([0.3, 0.1, 0.0]), "stance_foot": np.array([0.6, -0.1, 0.0]),
            "stance_patch_vertices": patch(0.45, -1), "left_patch_vertices": patch(0.2, 0),
            "right_patch_vertices": patch(0.45, -1),
            "preview_patch_vertices": np.r_[patch(0.775, 0), patch(1.02, -1), patch(1.35, 0), patch(1.6, -1)]}


def _time(fn, calls: int, warmup: int = 100) -> list:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(calls):
        t0 = time.perf_counter_ns()
        fn()
        out.append((time.perf_counter_ns() - t0) * 1e-9)
    return out


def bench_network(net: OracleNetwork, calls: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    sc = _scene(rng)
    x = features.inputs_from_cycle(sc)
    X = x + 0.01 * rng.normal(size=(calls, features.N_INPUTS))
    land = sc["preview_patch_vertices"][:12]

    def step():
        xi = features.inputs_from_cycle(sc)
        y = net.predict(xi)
        return features.local_objective_from_outputs(y, sc["stance_foot"], sc["stance_patch_vertices"], land)

    res = {"family": net.meta.get("family"), "hidden": [int(w.shape[0]) for w in net.weights[:-1]],
           "predict_single": stats(_time(lambda: net.predict(x), calls)),
           "oracle_step": stats(_time(step, calls))}
    batch = _time(lambda: net.predict(X), 20, warmup=2)
    res["predict_batch_per_row"] = float(np.median(batch)) / calls
    try:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        layers = []
        for i, (w, b) in enumerate(zip(net.weights, net.biases)):
            lin = torch.nn.Linear(w.shape[1], w.shape[0])
            with torch.no_grad():
                lin.weight.copy_(torch.tensor(w))
                lin.bias.copy_(torch.tensor(b))
            layers += [lin] + ([torch.nn.ReLU()] if i < len(net.weights) - 1 else [])
        model = torch.nn.Sequential(*layers).eval()
        xt = torch.tensor((x - net.input_mean) / net.input_std, dtype=torch.float32)[None]

        def tstep():
            with torch.no_grad():
                return model(xt)
        res["torch_single"] = stats(_time(tstep, calls))
        torch.set_num_threads(threads)
    except ImportError:
        res["torch_single"] = None
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--oracle", nargs="*", default=[], help="trained oracle files (.json or .safetensors)")
    ap.add_argument("--out", default="artifacts/bench/oracle.json")
    ap.add_argument("--calls", type=int, default=1000)
    a = ap.parse_args(argv)
    nets = [OracleNetwork.load(p) for p in a.oracle] or [random_network()]
    results = {"calls": a.calls, "target_predict_single_s": 1e-4, "oracles": []}
    for p, net in zip(a.oracle or ["random"], nets):
        r = bench_network(net, a.calls)
        r["source"] = str(p)
        results["oracles"].append(r)
        print(f"{r['family']}: predict {r['predict_single']['median'] * 1e6:.1f} us median "
              f"(p90 {r['predict_single']['p90'] * 1e6:.1f}), whole oracle step "
              f"{r['oracle_step']['median'] * 1e6:.1f} us, batch {r['predict_batch_per_row'] * 1e6:.2f} us/row, "
              f"torch {r['torch_single']['median'] * 1e6:.1f} us" if r.get("torch_single") else "")
    out = Path(a.out)
    path = write_bench(out.stem, results, root=out.parent if out.is_absolute() else Path.cwd() / out.parent)
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
