"""pycma's state after eight generations on fixed steps: the reference of
`optim::cmaes::tests::active_generations_agree_with_pycmas` (``--dd 0``) and
`dd_generations_agree_with_pycmas` (``--dd 1``).

    benches/peers/.venv/bin/python benches/peers/pycma_steps.py --dd 0

pycma 4.6 (benches/peers/requirements.txt), n = 4, popsize 8, mean 0.5,
sigma 0.2, no bounds, no mirrors. Its sampler is replaced by one that
returns the test's steps, after the ``update_now`` a real ``ask`` does (the
eigendecomposition of C); the cost is the test's.
"""

import argparse
import math
import warnings

import numpy as np

warnings.filterwarnings("ignore")  # pycma's note that matplotlib is missing
import cma  # noqa: E402

N, LAMBDA, GENERATIONS = 4, 8, 8


def steps(g):
    """The steps of generation g, as the Rust test draws them."""
    return np.array(
        [[1.5 * math.sin(1 + k + 3 * i + 7 * g) for i in range(N)] for k in range(LAMBDA)]
    )


def cost(x):
    return sum((i + 1) ** 2 * (x[i] - 0.3) ** 2 for i in range(N))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dd", type=int, choices=(0, 1), default=0,
                   help="pycma's CMA_diagonal_decoding")
    a = p.parse_args()
    es = cma.CMAEvolutionStrategy(
        [0.5] * N, 0.2,
        {"popsize": LAMBDA, "verbose": -9, "CMA_mirrors": 0,
         "CMA_diagonal_decoding": a.dd, "seed": 1},
    )
    generation = [0]

    def sample(number, lazy_update_gap=None, **_):
        es.sm.update_now(lazy_update_gap)
        return steps(generation[0])

    es.sm.sample = sample
    for g in range(GENERATIONS):
        generation[0] = g
        xs = es.ask()
        drawn = (np.array(xs) - es.mean) / es.sigma / es.sigma_vec.scaling
        assert np.allclose(drawn, steps(g)), "pycma did not sample the given steps"
        es.tell(xs, [cost(x) for x in xs])
    show = lambda v: ", ".join(repr(float(x)) for x in np.ravel(v))  # noqa: E731
    print("sigma", repr(float(es.sigma)))
    print("mean", show(es.mean))
    print("p_sigma", show(es.adapt_sigma.ps))
    print("p_c", show(es.pc))
    for i, row in enumerate(es.sm.C):
        print(f"C[{i}]", show(row))
    if a.dd:
        print("D", show(es.sigma_vec.scaling))
    print("chiN", repr(float(cma.utilities.math.Mh.chiN(N))))


if __name__ == "__main__":
    main()
