"""`python -m teleolearn.rprop`: how the library was built, and a 2-second self-check."""

import time

import numpy as np

from . import MLP, build_info


def main() -> None:
    print(build_info())
    X = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], float)
    Y = np.array([[0], [1], [1], [0]], float)
    solved = sum(MLP([2, 5, 1], ["sigmoid", "sigmoid"], seed=s).train(X, Y, target_mse=0.01).mse <= 0.01
                 for s in range(100))
    print(f"XOR 2-5-1, iRprop-, 100 seeds: {solved} solved")
    rng = np.random.default_rng(0)
    Xb = rng.uniform(0, 1, (10000, 5)).astype(np.float32)
    Yb = rng.uniform(0, 1, (10000, 1)).astype(np.float32)
    net = MLP([5, 20, 20, 1], ["sigmoid"] * 3, dtype=np.float32)
    t = time.perf_counter()
    net.train(Xb, Yb, epochs=100, threads=1)
    dt = time.perf_counter() - t
    print(f"5-20-20-1 float32, N=10000, 100 epochs: {dt:.3f} s ({6 * 561 * 10000 * 100 / dt / 1e9:.0f} GFLOP/s)")


if __name__ == "__main__":
    main()
