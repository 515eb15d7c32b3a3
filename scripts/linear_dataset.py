"""A dataset from a behaviour of another kind than the project's SAC policies: a noisy linear policy.

    python scripts/linear_dataset.py --env hopper --noise 0.1 --num-steps 200000

The linear policy ``a = W s + b`` starts from the ridge least-squares fit of the ``medium``
dataset's actions (a linear behaviour clone of the SAC snapshot: hopper ≈ 9 normalised) and is
improved by a small random search of our own in the real environment (antithetic directions,
top-b, step divided by the return spread, as ARS) until its deterministic score reaches
``--target-score``; the dataset is ``--num-steps`` transitions of it with Gaussian action noise
``--noise``, written as a local Minari dataset
``torchrl_bies/<env>/linear-noise<100σ>pct-n<steps>-v1`` under the data root (``-v0``: the first
edition, cut episodes and CPU-dependent bits, as the generated datasets'). Use it with

    python examples/bies.py env=hopper data=medium data.source=minari \\
        data.dataset_id=torchrl_bies/hopper/linear-noise10pct-n200000-v1 \\
        model.train.holdout_unit=rows model.train.max_epochs=40

(``data=medium`` only names the level in the run directory; the rows are the linear policy's.
``max_epochs=40`` is the budget the archived runs of ``docs/results_linear.md`` were trained with; today's default
is early stopping within 155,480 gradient steps.)
"""
from __future__ import annotations

import argparse

import numpy as np

from torchrl_bies.behavior.linear import fit_linear, random_search
from torchrl_bies.data import D4RL_REF_SCORES, data_root, load_offline_data, normalized_score
from torchrl_bies.behavior.collect import LinearBehavior, collect_sharded
from torchrl_bies.data.minari_io import minari_dataset_path, write_minari_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="hopper", choices=sorted(D4RL_REF_SCORES))
    parser.add_argument("--noise", type=float, default=0.1, help="action noise std")
    parser.add_argument("--num-steps", type=int, default=200_000)
    parser.add_argument("--target-score", type=float, default=30.0,
                        help="normalised score the linear policy is searched up to before collection")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--root", default=None, help="data root (default: $TORCHRL_BIES_DATA or the user cache)")
    args = parser.parse_args()
    if args.num_steps <= 0 or not args.noise >= 0:
        raise SystemExit("error: --num-steps must be positive and --noise non-negative")
    dataset_id = f"torchrl_bies/{args.env}/linear-noise{round(100 * args.noise)}pct-n{args.num_steps}-v1"
    root = data_root(args.root) / "minari"
    if minari_dataset_path(dataset_id, root).is_dir():
        print(f"{dataset_id} exists under {root}")
        return
    rows = load_offline_data(args.env, "medium", root=args.root).data[:]
    weight, bias = fit_linear(rows["observation"], rows["action"])
    weight, bias, searched = random_search(args.env, weight, bias, args.target_score, args.seed)
    print(f"linear policy: deterministic score {searched:.1f}")
    episodes = collect_sharded(args.env, LinearBehavior(weight, bias, args.noise), args.num_steps, seed=args.seed)
    returns = np.array([ep["rewards"].sum() for ep in episodes])
    score = float(normalized_score(args.env, returns).mean())
    write_minari_dataset(dataset_id, episodes, root, args.env, D4RL_REF_SCORES[args.env],
                         description=f"noisy linear policy (ridge fit of the medium actions, then random search to "
                                     f"{searched:.1f}), noise {args.noise}, "
                                     f"mean episode score {score:.1f}")
    steps = sum(len(ep["actions"]) for ep in episodes)
    print(f"{dataset_id}: {steps} transitions (whole episodes), {len(episodes)} episodes, mean normalised episode "
          f"score {score:.1f}")


if __name__ == "__main__":
    main()
