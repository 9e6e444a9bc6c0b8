"""Success and ADD(-S) of fixed moves, by direction and length, in ``StereoPose/Tabletop-v0``.

    python scripts/sweep_env.py --estimator checkpoints/estimator-mug.pt --episodes 100

Every episode (held-out seeds from ``--seed``) is replayed once per move
(``agents.evaluate.candidate_sweep``): left/right (x), up/down (y) and forward/back (z) of the
reference camera, each of ``--lengths`` metres, the query camera fixating the env's
*estimated* centre as in every episode. Prints success (ADD(-S) < 0.1 d) per direction and
length with 95 % bootstrap intervals over episodes, and the issue-14 figure: success of
sideways/up/down moves of 20-30 cm minus that of 0-5 cm (paired over episodes).
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.evaluate import candidate_sweep
from estimator.evaluation.intervals import bootstrap_mean, paired_difference
from estimator.io import atomic_write_json

DIRECTIONS = {
    "right": (1, 0, 0), "left": (-1, 0, 0), "down": (0, 1, 0), "up": (0, -1, 0),
    "forward": (0, 0, 1), "back": (0, 0, -1),
}  # fmt: skip
"""Reference-camera axes (x right, y down, z forward)."""


def _plot(path: str, names: list[str], lengths: np.ndarray, succ: np.ndarray) -> None:
    """Success vs move length per direction, 95 % intervals over episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from estimator.io import atomic_write

    fig, ax = plt.subplots(figsize=(6, 4))
    for d, n in enumerate(names):
        ivs = [bootstrap_mean(succ[:, d, k].astype(float)) for k in range(len(lengths))]
        mean = np.array([iv.value for iv in ivs])
        err = np.array([[iv.value - iv.low for iv in ivs], [iv.high - iv.value for iv in ivs]])
        ax.errorbar(100 * lengths, 100 * mean, yerr=100 * err, marker="o", capsize=2, label=n)
    ax.set_xlabel("move length (cm), query fixating the estimated centre")
    ax.set_ylabel("ADD(-S) < 0.1 d (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(ncol=3, fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=110))
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--estimator", required=True, help="exported estimator or checkpoint")
    p.add_argument("--object", default="mug")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=5_000_000, help="first episode seed (held out)")
    p.add_argument(
        "--lengths", type=float, nargs="+", default=[0.025, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3]
    )
    p.add_argument("--json", default=None, help="also write the tables here")
    p.add_argument("--plot", default=None, help="also draw success vs move length here (PNG)")
    a = p.parse_args(argv)

    lengths = np.asarray(a.lengths, np.float64)
    names = list(DIRECTIONS)
    cands = np.array([np.asarray(DIRECTIONS[n], float) * L for n in names for L in lengths])
    seeds = list(range(a.seed, a.seed + a.episodes))
    sweep = candidate_sweep(
        cands, seeds, object=a.object, estimator=a.estimator, max_baseline=float(lengths.max())
    )
    succ = sweep.success.reshape(len(seeds), len(names), len(lengths))  # (E, D, L)
    add = sweep.add.reshape(succ.shape)
    print(f"success (ADD(-S) < 0.1 d) over {len(seeds)} episodes, seeds {seeds[0]}..{seeds[-1]}")
    print("direction " + "".join(f"{100 * L:>9.1f}cm" for L in lengths))
    for d, n in enumerate(names):
        print(
            f"{n:9s} "
            + "".join(f"{100 * succ[:, d, k].mean():>10.1f}%" for k in range(len(lengths)))
        )
    lateral = [names.index(n) for n in ("right", "left", "down", "up")]
    near = lengths <= 0.05 + 1e-9
    far = (lengths >= 0.2 - 1e-9) & (lengths <= 0.3 + 1e-9)
    s_near = succ[:, lateral][:, :, near].mean((1, 2))  # (E,) per-episode rate
    s_far = succ[:, lateral][:, :, far].mean((1, 2))
    iv_n, iv_f = bootstrap_mean(s_near), bootstrap_mean(s_far)
    diff = paired_difference(s_far, s_near)
    print(
        f"sideways/up/down: 0-5 cm {100 * iv_n.value:.1f} % [{100 * iv_n.low:.1f}, "
        f"{100 * iv_n.high:.1f}], 20-30 cm {100 * iv_f.value:.1f} % [{100 * iv_f.low:.1f}, "
        f"{100 * iv_f.high:.1f}]; far - near {100 * diff.value:+.1f} points "
        f"[{100 * diff.low:+.1f}, {100 * diff.high:+.1f}]"
    )
    print("median ADD(-S) / cm: " + ", ".join(
        f"{n} {100 * np.median(add[:, d, -1]):.1f}" for d, n in enumerate(names)
    ) + f" (at {100 * lengths[-1]:.0f} cm)")  # fmt: skip
    if a.plot:
        _plot(a.plot, names, lengths, succ)
    if a.json:
        atomic_write_json(
            a.json,
            {
                "seeds": seeds, "lengths_m": lengths.tolist(), "directions": names,
                "success": succ.tolist(), "add_or_add_s_m": add.tolist(),
                "near": iv_n._asdict(), "far": iv_f._asdict(), "far_minus_near": diff._asdict(),
            },
        )  # fmt: skip


if __name__ == "__main__":
    main()
