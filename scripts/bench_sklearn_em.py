#!/usr/bin/env python3
"""Wall-clock time of scikit-learn's GaussianMixture on the same ln K values and at the
same tolerance as guvsort's batch EM (`examples/em_timing.rs`), for the bench report.

Why: the paper fits its ln K mixture with scikit-learn; guvsort's `mixture::fit` must
reach the same optimum and should not be slower. sklearn's `tol` is, like guvsort's,
the change of the mean log-likelihood per sample between EM iterations, so the two are
compared at equal `tol` (1e-10, guvsort's default; sklearn's default 1e-3 stops far
from the optimum on these data, also printed).

Inputs: text files with one value per line. To make them:

    # the 3-component ridge values em_timing fits (n = 5 000 and 20 000, seed 1)
    cargo run --release --no-default-features --example em_timing -- --dump /tmp
    # uncensored ln K of a 20 000-event mixed scene, as analyze fits them
    guvsort simulate --scene mixed --events 20000 --seed 1 --out /tmp/m20k.rtdc
    guvsort analyze /tmp/m20k.rtdc --components 3 --events /tmp/m20k.tsv
    python3 scripts/bench_sklearn_em.py --lnk-from-tsv /tmp/m20k.tsv /tmp/m20k_lnk.txt

Run (numpy and scikit-learn in a throwaway venv):

    python3 -m venv /tmp/skl-venv && /tmp/skl-venv/bin/pip install scikit-learn numpy
    /tmp/skl-venv/bin/python scripts/bench_sklearn_em.py /tmp/ridge_5000.txt \
        /tmp/ridge_20000.txt /tmp/m20k_lnk.txt

Fit: GaussianMixture(n_components=3, covariance_type='full', tol, max_iter, n_init=10,
random_state=0), for (tol, max_iter) = (1e-10, 2000) (guvsort analyze's options),
(1e-10, 100000) (converged) and (1e-3, 100) (sklearn's defaults). Printed per fit: the
best and median wall-clock of `--repeat` runs (default 3), the mean log-likelihood
(gm.score), n_iter_ and converged_ of the best initialisation, and the components
sorted by mean.
"""
import argparse
import csv
import math
import time

import numpy as np
import sklearn
from sklearn.mixture import GaussianMixture

SETTINGS = [(1e-10, 2000), (1e-10, 100_000), (1e-3, 100)]


def lnk_from_tsv(tsv, out):
    """Uncensored ln K of the used events of an `analyze --events` file (what analyze fits)."""
    xs = []
    with open(tsv) as f:
        for row in csv.DictReader(f, delimiter="\t"):
            if row["reject"] not in ("-", "") or "stiff_censored" in row["flags"]:
                continue
            xs.append(math.log(float(row["k_direct"])))
    with open(out, "w") as f:
        f.write("".join(f"{v!r}\n" for v in xs))
    print(f"{out}: {len(xs)} values")


def bench(path, repeat):
    x = np.loadtxt(path).reshape(-1, 1)
    for tol, max_iter in SETTINGS:
        times = []
        for _ in range(repeat):
            gm = GaussianMixture(n_components=3, covariance_type="full", tol=tol, max_iter=max_iter, n_init=10, random_state=0)
            t = time.perf_counter()
            gm.fit(x)
            times.append((time.perf_counter() - t) * 1e3)
        times.sort()
        order = np.argsort(gm.means_[:, 0])
        w = gm.weights_[order]
        m = gm.means_[order, 0]
        s = np.sqrt(gm.covariances_[order, 0, 0])
        print(
            f"sklearn {sklearn.__version__} {path} n {len(x)} tol {tol:g} max_iter {max_iter}: "
            f"best {times[0]:.1f} ms, median {times[len(times) // 2]:.1f} ms; ll {gm.score(x):.10f} "
            f"n_iter {gm.n_iter_} converged {gm.converged_}; w {np.round(w, 4)} m {np.round(m, 4)} s {np.round(s, 4)}",
            flush=True,
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("files", nargs="*", help="value files, one number per line")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--lnk-from-tsv", nargs=2, metavar=("EVENTS.tsv", "OUT.txt"), help="write the uncensored ln K of an analyze --events file and exit")
    a = ap.parse_args()
    if a.lnk_from_tsv:
        lnk_from_tsv(*a.lnk_from_tsv)
        return
    for p in a.files:
        bench(p, a.repeat)


if __name__ == "__main__":
    main()
