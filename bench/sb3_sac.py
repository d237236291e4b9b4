#!/usr/bin/env python3
"""Compare the training throughput of guidec's SAC trainer (`guidec train
--algo g-sac`) with Stable-Baselines3's SAC on the same machine.

    pip install stable-baselines3 gymnasium torch   # CPU torch is large
    cargo build --release
    python3 bench/sb3_sac.py [--steps 3000] [--warmup 1000] [--threads K] [--marginal] [--repeat N]

Both learners use the same settings: two hidden layers of 256 units, batch
256, one gradient update per environment step after `--warmup` steps of
random actions, a 200 000-transition replay buffer, seed 0, on the CPU. Both
are timed for `--steps` environment steps (warm-up included) and reported
as env steps/s, with the ratio guidec / SB3 (target >= 3: guidec trains at
least three times as many steps per second as SB3). A third of the default
run is warm-up, which costs each learner little, so these figures are above
either's rate while it learns; `--marginal` runs both again for twice the
steps and reports the rate over the extra steps, all of them update steps.
`--repeat N` makes the whole measurement N times, the two learners taking
turns, and reports each round and the medians: on a shared 2-core machine
either learner's rate can move by a quarter between back-to-back runs.

guidec runs `guidec train --algo g-sac` with evaluation, checkpoints and the
final Table I evaluation turned off. Its figure is wall time around the
process (start-up and map loading included) and, where it prints one, its
own `(X env steps/s)`; both include the whole simulator, estimator and
observation pipeline, so guidec pays for a far heavier environment. SB3's
figure is `learn()` alone (after Python, torch and the model are set up),
so the like-for-like default ratio is guidec's own figure, its training
loop (which also times building its networks and replay buffer), against
SB3's; the process-wall ratio also charges guidec its start-up, map loading
and writing the model, card and curve. Both are printed; `--marginal`
cancels start-up out of both.

SB3 trains `SAC("MlpPolicy")` on a small gymnasium environment written
here: a 2-D point-mass boat steering to a random goal, with the same
observation width as guidec's G-SAC (39 float32 features: the 11 state
features, the rest zero where guidec has u, U^tau, u/U^tau and the TSUM crop) and a
2-D continuous action in [-1, 1]; episodes end at the goal or after 300
steps. The environment is numpy-only and costs a few microseconds a step
(the script measures and prints it), so SB3's figure is dominated by the
learner. Differences that remain: guidec's G-SAC also has a discrete fix
head (a Bernoulli beside the Gaussian, with its own temperature) that SB3's
SAC lacks, so guidec does slightly more work per update.

Threads: by default each learner keeps its own default and the script
reports it: torch's (one per core) and `guidec train`'s (one thread for
candle's matrix products unless RAYON_NUM_THREADS is set, the fastest on
two cores); `--threads K` sets `torch.set_num_threads(K)` and passes
`--threads K` to guidec.
"""

import argparse
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

OBS_LEN = 39  # guidec ObsVariant::Guided: STATE_LEN 11 + 3 + 5 x 5 crop
STATE_LEN = 11
MAX_STEPS = 300
DT = 0.5  # s
AREA = 100.0  # m, half-width of the square the goals are drawn in
GOAL_RADIUS = 3.0  # m
V_MAX = 2.0  # m/s
W_MAX = 0.6  # rad/s


def make_env_class():
    import gymnasium as gym
    import numpy as np

    class PointBoat(gym.Env):
        """Point-mass boat: action [speed, turn] in [-1, 1]^2; reward is
        progress towards the goal (m) minus a small time cost, +10 at it."""

        metadata = {"render_modes": []}

        def __init__(self):
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_LEN,), dtype=np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
            self._obs = np.zeros(OBS_LEN, dtype=np.float32)

        def _observe(self):
            dx, dy = self.goal[0] - self.x, self.goal[1] - self.y
            d = math.hypot(dx, dy)
            bearing = math.atan2(dy, dx) - self.psi
            o = self._obs
            o[0] = self.x / AREA
            o[1] = self.y / AREA
            o[2] = math.cos(self.psi)
            o[3] = math.sin(self.psi)
            o[4] = self.v / V_MAX
            o[5] = self.w / W_MAX
            o[6] = min(d / AREA, 3.0)
            o[7] = math.cos(bearing)
            o[8] = math.sin(bearing)
            o[9] = 1.0 - min(d / self.d0, 1.0)
            o[10] = 1.0  # the goal leg
            # o[11:] stay zero: guidec's u, U^tau and the TSUM crop
            return o.copy(), d

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            r = self.np_random
            self.x, self.y = 0.0, 0.0
            self.psi = float(r.uniform(-math.pi, math.pi))
            self.v, self.w = 0.0, 0.0
            self.goal = r.uniform(-AREA, AREA, size=2)
            self.d0 = max(math.hypot(*self.goal), 1.0)
            self.t = 0
            obs, self.d = self._observe()
            return obs, {}

        def step(self, action):
            a = np.clip(action, -1.0, 1.0)
            # first-order response to the commanded speed and turn rate
            self.v += 0.5 * (0.5 * (a[0] + 1.0) * V_MAX - self.v)
            self.w += 0.5 * (a[1] * W_MAX - self.w)
            self.psi = (self.psi + self.w * DT + math.pi) % (2 * math.pi) - math.pi
            self.x += self.v * math.cos(self.psi) * DT
            self.y += self.v * math.sin(self.psi) * DT
            self.t += 1
            obs, d = self._observe()
            reward = (self.d - d) - 0.01
            self.d = d
            terminated = d < GOAL_RADIUS
            if terminated:
                reward += 10.0
            truncated = not terminated and self.t >= MAX_STEPS
            return obs, float(reward), terminated, truncated, {}

    return PointBoat


def env_cost_us(env_cls, n=2000):
    """Microseconds per env step with random actions (no learner)."""
    import numpy as np

    env = env_cls()
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    acts = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    t0 = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return (time.perf_counter() - t0) / n * 1e6


def run_sb3(args):
    try:
        import torch
        from stable_baselines3 import SAC
        import gymnasium  # noqa: F401
    except ImportError as e:
        print(
            f"error: SB3's side needs stable-baselines3, gymnasium and torch ({e}); "
            "pip install stable-baselines3 gymnasium torch",
            file=sys.stderr,
        )
        sys.exit(2)
    if args.threads:
        torch.set_num_threads(args.threads)
    env_cls = make_env_class()
    us = env_cost_us(env_cls)
    env = env_cls()
    model = SAC(
        "MlpPolicy",
        env,
        policy_kwargs=dict(net_arch=[256, 256]),
        batch_size=256,
        train_freq=1,
        gradient_steps=1,
        learning_starts=args.warmup,
        buffer_size=200_000,
        seed=0,
        device="cpu",
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(total_timesteps=args.steps)
    wall = time.perf_counter() - t0
    return {
        "wall": wall,
        "sps": args.steps / wall,
        "updates": int(getattr(model, "_n_updates", 0)),
        "episodes": int(getattr(model, "_episode_num", 0)),
        "env_us": us,
        "torch_threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
    }


def run_guidec(args):
    exe = os.path.abspath(args.guidec) if args.guidec else os.path.join(ROOT, "target", "release", "guidec")
    if not os.path.isfile(exe):
        print(f"error: no guidec binary at {exe}; run `cargo build --release` first", file=sys.stderr)
        sys.exit(2)
    env = dict(os.environ)
    help_text = subprocess.run([exe, "train", "--help"], cwd=ROOT, env=env, capture_output=True, text=True).stdout
    if "--warmup" not in help_text:
        print(
            f"error: {exe} has no `train --warmup` (an older build?); run `cargo build --release` first",
            file=sys.stderr,
        )
        sys.exit(2)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            exe, "train", "--algo", "g-sac", "--steps", str(args.steps), "--seed", "0",
            "--hidden", "256,256", "--warmup", str(args.warmup), "--eval-every", "0",
            "--final-trials", "0", "--checkpoint-every", "0", "--out", tmp,
        ]
        if args.threads:
            cmd += ["--threads", str(args.threads)]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if p.returncode != 0:
        print(f"error: guidec exited {p.returncode}: {' '.join(cmd)}", file=sys.stderr)
        sys.stderr.write(p.stdout + p.stderr)
        sys.exit(2)
    lines = p.stdout.strip().splitlines()
    line = next((l for l in lines if l.startswith("g-sac:")), lines[-1] if lines else "")
    m = re.search(r"\(([\d.]+) env steps/s\)", p.stdout)
    return {
        "wall": wall,
        "sps": args.steps / wall,
        "printed_sps": float(m.group(1)) if m else None,
        "line": line.strip(),
        "threads": (
            f"--threads {args.threads}" if args.threads
            else f"RAYON_NUM_THREADS={env['RAYON_NUM_THREADS']}" if env.get("RAYON_NUM_THREADS")
            else "guidec's default, 1"
        ),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="environment steps for each learner (default 3000)")
    ap.add_argument("--warmup", type=int, default=1000, help="random-action steps before updates (default 1000)")
    ap.add_argument("--guidec", default=None, help="the guidec binary (default: target/release/guidec in the repo)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads and guidec's --threads (default: each its own)")
    ap.add_argument("--skip-guidec", action="store_true", help="time SB3 only (checks the script's SB3 half)")
    ap.add_argument("--marginal", action="store_true",
                    help="also run each learner for twice --steps and report the rate over the extra steps, "
                         "every one of them an update step (no warm-up, no start-up)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="make the whole measurement this many times, the learners taking turns, "
                         "and report the medians (default 1)")
    args = ap.parse_args()
    if args.steps < 1 or args.warmup < 0:
        ap.error("--steps must be >= 1 and --warmup >= 0")
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")

    print(f"machine: {os.cpu_count()} CPUs; {args.steps} steps, {args.warmup} warm-up, hidden 256,256, batch 256"
          + (f"; {args.repeat} rounds" if args.repeat > 1 else ""))
    rounds = []
    for r in range(args.repeat):
        if args.repeat > 1:
            print(f"round {r + 1} of {args.repeat}:")
        rounds.append(measure(args))
    if args.repeat > 1:
        med = statistics.median
        print(f"medians over {args.repeat} rounds:")
        if not args.skip_guidec:
            print(f"  default run: guidec {med(x['g'] for x in rounds):.1f} (process wall), SB3 "
                  f"{med(x['s'] for x in rounds):.1f} (learn()) env steps/s; ratio "
                  f"{med(x['g'] / x['s'] for x in rounds):.2f}x")
            if all("gp" in x for x in rounds):
                print(f"  default run, training loop against training loop: guidec {med(x['gp'] for x in rounds):.1f}, "
                      f"SB3 {med(x['s'] for x in rounds):.1f} env steps/s; ratio "
                      f"{med(x['gp'] / x['s'] for x in rounds):.2f}x")
        else:
            print(f"  default run: SB3 {med(x['s'] for x in rounds):.1f} env steps/s")
        if args.marginal:
            if not args.skip_guidec:
                print(f"  marginal: guidec {med(x['gm'] for x in rounds):.1f}, SB3 {med(x['sm'] for x in rounds):.1f} "
                      f"env steps/s; ratio {med(x['gm'] / x['sm'] for x in rounds):.2f}x")
            else:
                print(f"  marginal: SB3 {med(x['sm'] for x in rounds):.1f} env steps/s")
    print("differences: guidec steps its full simulator/estimator/observation pipeline and trains an extra "
          "discrete fix head; SB3 steps a numpy point-mass env with a 2-D Box action only")


def measure(args):
    """One round: each learner for --steps (and, with --marginal, twice
    that); prints the round's figures and returns its rates."""
    out = {}
    g = None
    if not args.skip_guidec:
        g = run_guidec(args)
    s = run_sb3(args)
    out["s"] = s["sps"]
    if g:
        out["g"] = g["sps"]
        if g["printed_sps"] is not None:
            out["gp"] = g["printed_sps"]
        printed = f", guidec's own figure {g['printed_sps']:.1f}" if g["printed_sps"] is not None else ""
        print(f"guidec g-sac:   {g['sps']:8.1f} env steps/s  ({g['wall']:.1f} s wall incl. start-up{printed}; "
              f"compute threads: {g['threads']})")
        print(f"  {g['line']}")
    print(f"SB3 SAC:        {s['sps']:8.1f} env steps/s  ({s['wall']:.1f} s in learn(); {s['updates']} updates, "
          f"{s['episodes']} episodes; torch {s['torch_version']}, {s['torch_threads']} threads; "
          f"env {s['env_us']:.1f} us/step)")
    if g:
        ratio = g["sps"] / s["sps"]
        verdict = lambda r: "meets" if r >= 3.0 else "misses"
        print(f"ratio guidec / SB3, guidec's process wall against SB3's learn(): {ratio:.2f}x; "
              f"{verdict(ratio)} the target >= 3x")
        if g["printed_sps"]:
            own = g["printed_sps"] / s["sps"]
            print(f"ratio guidec / SB3, training loop against training loop (guidec's own figure, which also "
                  f"times building its networks and replay, against SB3's learn()): {own:.2f}x; "
                  f"{verdict(own)} the target >= 3x")
    if args.marginal:
        # the same runs at twice the steps: the difference is steps update
        # steps of each learner, with warm-up and start-up cancelled out
        long_args = argparse.Namespace(**{**vars(args), "steps": 2 * args.steps})
        g2 = run_guidec(long_args) if g else None
        s2 = run_sb3(long_args)
        s_m = args.steps / (s2["wall"] - s["wall"])
        out["sm"] = s_m
        print(f"marginal, steps {args.steps} to {2 * args.steps} (each one an update step):")
        print(f"  SB3 SAC:      {s_m:8.1f} env steps/s ({1e3 / s_m:.2f} ms a step)")
        if g2:
            g_m = args.steps / (g2["wall"] - g["wall"])
            out["gm"] = g_m
            print(f"  guidec g-sac: {g_m:8.1f} env steps/s ({1e3 / g_m:.2f} ms a step)")
            print(f"  ratio guidec / SB3: {g_m / s_m:.2f}x; 3x SB3 leaves {1e3 / (3 * s_m):.2f} ms a step "
                  "(set it against `cargo bench --bench sac`'s printed peak)")
    return out


if __name__ == "__main__":
    main()
