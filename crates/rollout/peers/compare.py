"""grip's MPPI against PyTorch and pytorch_mppi: same machine, same run,
same weights, same MPPI settings (compare.sh sets up the scratch venv).

For each configuration it runs, one after the other:
  grip          `mppi_peers time` (crates/rollout/examples/mppi_peers.rs);
  torch         the same iteration written in PyTorch: the k + 1 MLPs
                stacked and evaluated with one batched matmul per layer
                (bmm over the MLPs), RK4 per MLP, the world-frame update,
                the same cost, softmin weights and Savitzky-Golay smoothing;
  pytorch_mppi  pytorch_mppi.MPPI driving that same torch model.
Before timing anything it checks that the torch model reproduces grip's
rollouts of fixed controls from the same checkpoint.
"""

import argparse
import json
import math
import pathlib
import statistics
import subprocess
import sys
import time

import numpy as np
import torch
from pytorch_mppi import MPPI
from safetensors.numpy import load_file

DT, LAMBDA = 0.1, 0.1
SIGMA = [0.5, 1.0]
U_MIN, U_MAX = -2.0, 2.0
GOAL = (5.0, 0.0)
X0 = [0.0, 0.0, 0.0, 0.5, 0.0, 0.0]
SG5 = [-3 / 35, 12 / 35, 17 / 35, 12 / 35, -3 / 35]

# name, model, samples, horizon, threads, iterations
CONFIGS = [
    ("robot k=3 2x16, 100 x 25", "robot", 100, 25, 1, 50),
    ("robot k=3 2x16, 100 x 25", "robot", 100, 25, 2, 50),
    ("paper k=8 2x128, 256 x 25", "paper", 256, 25, 1, 15),
    ("paper k=8 2x128, 256 x 25", "paper", 256, 25, 2, 15),
    ("paper k=8 2x128, 3000 x 100", "paper", 3000, 100, 2, 3),
]


class FeTorch:
    """A grip_fe checkpoint as torch tensors: every layer's weights of
    all MLPs stacked (M, in, out), bases first, then the average function
    (the order grip_fe::Model::mlps writes them)."""

    def __init__(self, model_dir: pathlib.Path, alpha: float):
        manifest = json.loads((model_dir / "manifest.json").read_text())
        arch, norm = manifest["architecture"], manifest["normalization"]
        tensors = load_file(str(model_dir / "weights.safetensors"))
        if arch.get("integrator", "rk4") != "rk4":
            raise SystemExit(f"{model_dir}: this comparison integrates by RK4 only, not {arch['integrator']}")
        k = arch["num_basis"]
        self.mlps = k + (1 if arch["average_function"] else 0)
        layers = len(arch["hidden"]) + 1

        def stacked(layer, part):
            return torch.from_numpy(np.stack([tensors[f"mlp{m:02}.layer{layer}.{part}"] for m in range(self.mlps)]))

        # On disk (out, in) as nn.Linear; bmm wants (M, in, out).
        self.weights = [stacked(l, "weight").transpose(1, 2).contiguous() for l in range(layers)]
        self.biases = [stacked(l, "bias").unsqueeze(1) for l in range(layers)]
        self.mean = torch.tensor(norm["input_mean"])
        self.std = torch.tensor(norm["input_std"])
        self.scale = torch.tensor(norm["output_scale"])
        coef = [alpha] * k + ([1.0] if arch["average_function"] else [])
        self.coef = torch.tensor(coef).view(self.mlps, 1, 1)
        self.act = torch.tanh if arch["activation"] == "tanh" else torch.relu
        self.n = arch["state_dim"]

    def derivative(self, x, u):
        """x (M, B, n) one stage state per MLP, u (M, B, m) -> dx/dt (M, B, n)."""
        h = (torch.cat([x, u], dim=-1) - self.mean) / self.std
        last = len(self.weights) - 1
        for l, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = torch.baddbmm(b, h, w)
            if l < last:
                h = self.act(h)
        return h * self.scale

    def step(self, s, u, dt=DT):
        """World-frame states (B, 6) and controls (B, 2) one step on."""
        body = torch.cat([torch.zeros_like(s[:, :3]), s[:, 3:]], dim=1)
        x = body.unsqueeze(0).expand(self.mlps, -1, -1)
        uu = u.unsqueeze(0).expand(self.mlps, -1, -1)
        k1 = self.derivative(x, uu)
        k2 = self.derivative(x + 0.5 * dt * k1, uu)
        k3 = self.derivative(x + 0.5 * dt * k2, uu)
        k4 = self.derivative(x + dt * k3, uu)
        d = (dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4) * self.coef).sum(0)
        cos, sin = torch.cos(s[:, 2]), torch.sin(s[:, 2])
        px = s[:, 0] + cos * d[:, 0] - sin * d[:, 1]
        py = s[:, 1] + sin * d[:, 0] + cos * d[:, 1]
        yaw = torch.remainder(s[:, 2] + d[:, 2] + math.pi, 2 * math.pi) - math.pi
        return torch.cat([px[:, None], py[:, None], yaw[:, None], s[:, 3:] + d[:, 3:]], dim=1)


def stage_cost(s, u):
    return (s[:, 0] - GOAL[0]) ** 2 + (s[:, 1] - GOAL[1]) ** 2 + 0.01 * (u * u).sum(-1)


def terminal_cost(s):
    return 10 * ((s[:, 0] - GOAL[0]) ** 2 + (s[:, 1] - GOAL[1]) ** 2)


class TorchMppi:
    """grip_mppi's iteration (crates/mppi/src/planner.rs) in torch."""

    def __init__(self, model, samples, horizon, seed=0):
        self.model, self.k, self.h = model, samples, horizon
        self.u = torch.zeros(horizon, 2)
        self.sigma = torch.tensor(SIGMA)
        self.inv_var = 1 / self.sigma**2
        self.gen = torch.Generator().manual_seed(seed)
        self.sg = torch.tensor(SG5).view(1, 1, 5)
        self.warm = False

    def plan(self, x0):
        if self.warm:
            self.u = torch.cat([self.u[1:], self.u[-1:]])
        eps = torch.randn(self.h, self.k, 2, generator=self.gen) * self.sigma
        eps[:, 0] = 0
        v = (self.u[:, None, :] + eps).clamp(U_MIN, U_MAX)
        eps = v - self.u[:, None, :]
        s = x0.expand(self.k, -1)
        cost = torch.zeros(self.k)
        for t in range(self.h):
            s = self.model.step(s, v[t])
            cost = cost + stage_cost(s, v[t]) + LAMBDA * (self.u[t] * self.inv_var * eps[t]).sum(-1)
        cost = cost + terminal_cost(s)
        w = torch.softmax(-(cost - cost.min()) / LAMBDA, dim=0)
        du = (w[None, :, None] * eps).sum(1)
        # Ends repeat, as grip_mppi::savitzky_golay does.
        padded = torch.cat([du[:1], du[:1], du, du[-1:], du[-1:]]).T.unsqueeze(1)
        du = torch.nn.functional.conv1d(padded, self.sg).squeeze(1).T
        self.u = (self.u + du).clamp(U_MIN, U_MAX)
        s, total = x0.view(1, -1), torch.zeros(1)
        for t in range(self.h):
            s = self.model.step(s, self.u[t : t + 1])
            total = total + stage_cost(s, self.u[t : t + 1])
        self.warm = True
        return self.u[0]


def pytorch_mppi_controller(model, samples, horizon):
    return MPPI(
        lambda s, a: model.step(s, a),
        lambda s, a: stage_cost(s, a),
        6,
        torch.diag(torch.tensor(SIGMA) ** 2),
        num_samples=samples,
        horizon=horizon,
        device="cpu",
        terminal_state_cost=lambda states, actions: terminal_cost(states[..., -1, :].reshape(-1, 6)).view(1, -1),
        lambda_=LAMBDA,
        u_min=torch.tensor([U_MIN, U_MIN]),
        u_max=torch.tensor([U_MAX, U_MAX]),
    )


# Every side warms up for at least this long as well as its iterations:
# an idle core of a virtual machine (or one at a low clock) takes a few
# hundred milliseconds of work to come up to speed, which showed as grip's
# two-thread robot row at 1.69 ms after 3 warm-up iterations against
# 0.85 ms after 400.
WARM_S = 1.0


def timed(call, iterations, warmup):
    start = time.perf_counter()
    done = 0
    while done < warmup or time.perf_counter() - start < WARM_S:
        call()
        done += 1
    ms = []
    for _ in range(iterations):
        start = time.perf_counter()
        call()
        ms.append((time.perf_counter() - start) * 1e3)
    return statistics.median(ms)


def check_rollouts(binary, models, name):
    """The torch model must reproduce grip's rollouts before its time counts."""
    ours = json.loads(subprocess.run([binary, "rollout", "--model", str(models / name)], check=True, capture_output=True, text=True).stdout)
    model = FeTorch(models / name, ours["alpha"])
    states = torch.tensor(ours["states"][0]).view(-1, 6)
    worst = 0.0
    with torch.no_grad():
        for t, controls in enumerate(ours["controls"]):
            states = model.step(states, torch.tensor(controls).view(-1, 2), ours["dt"])
            want = torch.tensor(ours["states"][t + 1]).view(-1, 6)
            worst = max(worst, (states - want).abs().max().item())
    return worst


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grip", required=True, help="the built mppi_peers example binary")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("target/peers"))
    ap.add_argument("--quick", action="store_true", help="a few iterations each, and no 3000 x 100 row")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    models = args.out / "models"
    subprocess.run([args.grip, "models", "--out", str(models)], check=True)
    torch.set_grad_enabled(False)

    for name in ("robot", "paper"):
        worst = check_rollouts(args.grip, models, name)
        print(f"rollouts of {name}: torch vs grip, largest state difference {worst:.2e}", flush=True)
        if not worst < 1e-3:
            sys.exit(f"the torch model does not reproduce grip's {name} rollouts ({worst:.2e}): no timing is comparable")

    cpu = cpu_model()
    print(f"CPU: {cpu['model']} ({cpu['cores']} cores; AVX-512 {'yes' if cpu['avx512'] else 'no'}, "
          f"AVX2 + FMA {'yes' if cpu['avx2'] else 'no'})", flush=True)
    rows = []
    configs = [c for c in CONFIGS if not (args.quick and c[2] >= 1000)]
    for label, name, samples, horizon, threads, iterations in configs:
        if args.quick:
            iterations = min(iterations, 5)
        warmup = 1 if samples >= 1000 else 3
        torch.set_num_threads(threads)
        ours = json.loads(
            subprocess.run(
                [args.grip, "time", "--model", str(models / name), "--samples", str(samples), "--horizon", str(horizon),
                 "--threads", str(threads), "--iterations", str(iterations), "--warmup", str(warmup),
                 "--warmup-seconds", str(WARM_S)],
                check=True, capture_output=True, text=True,
            ).stdout
        )
        model = FeTorch(models / name, 0.2)
        x0 = torch.tensor(X0)
        ours_torch = TorchMppi(model, samples, horizon)
        t_torch = timed(lambda: ours_torch.plan(x0), iterations, warmup)
        ctrl = pytorch_mppi_controller(model, samples, horizon)
        t_pm = timed(lambda: ctrl.command(x0, shift_nominal_trajectory=True), iterations, warmup)
        row = {
            "configuration": label, "threads": threads, "iterations": iterations,
            "grip_ms": ours["median_ms"], "grip_path": ours["isa"], "torch_ms": t_torch, "pytorch_mppi_ms": t_pm,
        }
        rows.append(row)
        print(
            f"{label}, {threads} thread(s): grip ({row['grip_path']}) {row['grip_ms']:.3f} ms, torch {t_torch:.2f} ms "
            f"({t_torch / row['grip_ms']:.1f}x), pytorch_mppi {t_pm:.2f} ms ({t_pm / row['grip_ms']:.1f}x)",
            flush=True,
        )

    meta = {"torch": torch.__version__, "python": sys.version.split()[0], "cpu": cpu, "rows": rows}
    (args.out / "peers.json").write_text(json.dumps(meta, indent=2) + "\n")
    lines = [
        f"CPU: {cpu['model']}, AVX-512 {'yes' if cpu['avx512'] else 'no'}; torch {torch.__version__}",
        "",
        "| configuration | threads | grip path | grip (ms) | PyTorch (ms) | pytorch_mppi (ms) | PyTorch / grip | pytorch_mppi / grip |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['configuration']} | {r['threads']} | {r['grip_path']} | {r['grip_ms']:.3g} | {r['torch_ms']:.3g} | {r['pytorch_mppi_ms']:.3g} "
            f"| {r['torch_ms'] / r['grip_ms']:.1f}x | {r['pytorch_mppi_ms'] / r['grip_ms']:.1f}x |"
        )
    (args.out / "peers.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wrote {args.out / 'peers.json'} and {args.out / 'peers.md'}")


def cpu_model() -> dict:
    """The CPU as lscpu names it, with its family and model numbers (a VM's
    "AMD EPYC" alone does not tell Zen 1 from Zen 5), and whether it has the
    vector paths grip picks from."""
    info = pathlib.Path("/proc/cpuinfo").read_text() if pathlib.Path("/proc/cpuinfo").exists() else ""

    def field(name: str) -> str:
        return next((l.split(":", 1)[1].strip() for l in info.splitlines() if l.split(":", 1)[0].strip() == name), "?")

    model = f"{field('model name')} (family {field('cpu family')} model {field('model')})"
    flags = set(next((l.split(":", 1)[1].split() for l in info.splitlines() if l.startswith("flags")), []))
    return {
        "model": model,
        "cores": info.count("processor\t:"),
        "avx512": {"avx512f", "avx512dq"} <= flags,
        "avx2": {"avx2", "fma"} <= flags,
    }


if __name__ == "__main__":
    main()
