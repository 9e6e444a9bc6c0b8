"""Soak-test the Tabletop env: many steps in subprocess envs, watching for leaks and slowdown.

Runs ``agents.soak.soak`` (see its module docstring for what is measured and how) and, with
``--scene-cycles N``, ``agents.soak.scene_churn`` (N scene build/render/close cycles in this
process: a GL-context leak check). Prints one table; ``--json`` also writes the full report
(time series included) atomically. Throughput numbers depend on the machine and its load; the
first/last ratio is the quantity to compare (a slowdown within one run).

Usage:
    .venv/bin/python scripts/soak_env.py [--steps 10000] [--estimator analytic|fast|PATH]
        [--n-envs 2] [--dummy] [--warmup STEPS] [--scene-cycles 0] [--json soak.json]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from agents.soak import DEFAULT_FAST_CHECKPOINT, SoakConfig, scene_churn, soak
from estimator.io import atomic_write_json

REPO = Path(__file__).resolve().parents[1]


def _to_jsonable(x):
    if hasattr(x, "_asdict"):
        return {k: _to_jsonable(v) for k, v in x._asdict().items()}
    if isinstance(x, (list, tuple)):
        return [_to_jsonable(v) for v in x]
    return x


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=10_000, help="env steps, all envs together")
    p.add_argument("--estimator", default="fast", help="analytic | fast | checkpoint path")
    p.add_argument("--n-envs", type=int, default=2)
    p.add_argument("--dummy", action="store_true", help="DummyVecEnv (one process)")
    p.add_argument("--warmup", type=int, default=None, help="default: min(300, steps // 5)")
    p.add_argument("--sample-every", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fast-checkpoint", default=str(REPO / DEFAULT_FAST_CHECKPOINT))
    p.add_argument("--scene-cycles", type=int, default=0, help="also run N scene churn cycles")
    p.add_argument("--json", type=Path, default=None, help="write the full report here")
    args = p.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    config = SoakConfig(
        steps=args.steps,
        n_envs=args.n_envs,
        estimator=args.estimator,
        subprocess=not args.dummy,
        warmup_steps=args.warmup,
        sample_every=args.sample_every,
        seed=args.seed,
        fast_checkpoint=args.fast_checkpoint,
    )
    r = soak(config)
    print(
        f"soak: {r.steps} env steps ({r.warmup_steps} warm-up), {r.n_envs} envs in "
        f"{r.vec_env}, estimator {r.estimator}, {r.episodes} episodes, "
        f"found {100 * r.found_fraction:.0f}%, {r.wall_s:.1f} s"
    )
    print(f"{'':>12} {'start':>10} {'end':>10} {'change':>10}")
    for name, a, b in (
        ("rss_mb", r.rss_start_mb, r.rss_end_mb),
        ("fds", r.fds_start, r.fds_end),
        ("gl_fds", r.gl_fds_start, r.gl_fds_end),
        ("maps", r.maps_start, r.maps_end),
        ("threads", r.threads_start, r.threads_end),
    ):
        print(f"{name:>12} {a:>10.1f} {b:>10.1f} {b - a:>+10.1f}")
    print(f"{'rss peak':>12} {r.rss_peak_mb:>10.1f} MiB (parent + workers: pids {list(r.pids)})")
    print(
        f"steps/s first 10%: {r.steps_per_s_first:.2f}, last 10%: {r.steps_per_s_last:.2f}, "
        f"slowdown {100 * r.slowdown:+.1f}% (same-run ratio, not a timing target)"
    )
    payload = {"config": {k: getattr(config, k) for k in config.__dataclass_fields__}}
    payload["soak"] = _to_jsonable(r)
    if args.scene_cycles > 0:
        c = scene_churn(args.scene_cycles)
        print(
            f"scene churn: {c.cycles} cycles, rss {c.rss_start_mb:.1f} -> {c.rss_end_mb:.1f} MiB, "
            f"fds {c.fds_start} -> {c.fds_end}, gl_fds {c.gl_fds_start} -> {c.gl_fds_end}, "
            f"maps {c.maps_start} -> {c.maps_end}, threads {c.threads_start} -> {c.threads_end}"
        )
        payload["scene_churn"] = _to_jsonable(c)
    if args.json is not None:
        atomic_write_json(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
