#!/usr/bin/env python3
"""Reference fits of 1-D Gaussian mixtures on x = ln K, for guvsort's mixture tests.

Why: `core/src/mixture/batch.rs` fits the paper's "combined fitting" mixture (SCIENCE §6) with
its own EM. This script gives an independent answer (scikit-learn) on the same data so
the Rust test can compare weights, means, standard deviations and the mean
log-likelihood.

How it was run (the committed fixtures come from exactly this):

    /tmp/venv/bin/python scripts/make_gmm_fixture.py tests/fixtures

with Python 3, numpy 2.4.6 and scikit-learn 1.9.1 (the versions are also written into
each fixture under "generator").

Data sets (numpy.random.default_rng, seeds below):
  gmm_2.json  DOPC-like ln K + outliers: 92 % N(ln 0.19, 0.45), 8 % N(ln 0.06, 0.6), n = 2000
  gmm_3.json  the paper's 1000 DOPC + 1000 SM/Chol mix (SCIENCE §7): weights
              0.04/0.50/0.46, means ln 0.08 / ln 0.24 / ln 1.34, sds 0.55/0.58/1.17, n = 2000
Component counts are drawn exactly (multinomial), then the sample is shuffled.

Fit: GaussianMixture(n_components=k, covariance_type='full', tol=1e-10,
max_iter=10000, n_init=10, random_state=0). Components are sorted by mean; "sds" are
sqrt of the fitted variances (which include sklearn's reg_covar = 1e-6);
"mean_log_likelihood" is gm.score(X) (mean per-sample log-likelihood).
"""
import json
import math
import sys
from pathlib import Path

import numpy as np
import sklearn
from sklearn.mixture import GaussianMixture

SETS = {
    "gmm_2": dict(seed=20261213, n=2000, weights=[0.92, 0.08],
                  means=[math.log(0.19), math.log(0.06)], sds=[0.45, 0.6]),
    "gmm_3": dict(seed=20261214, n=2000, weights=[0.04, 0.50, 0.46],
                  means=[math.log(0.08), math.log(0.24), math.log(1.34)],
                  sds=[0.55, 0.58, 1.17]),
}


def draw(spec):
    rng = np.random.default_rng(spec["seed"])
    counts = rng.multinomial(spec["n"], spec["weights"])
    parts = [rng.normal(m, s, size=c) for m, s, c in zip(spec["means"], spec["sds"], counts)]
    x = np.concatenate(parts)
    rng.shuffle(x)
    return x, counts


def main(out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for name, spec in SETS.items():
        x, counts = draw(spec)
        k = len(spec["weights"])
        gm = GaussianMixture(n_components=k, covariance_type="full", tol=1e-10,
                             max_iter=10000, n_init=10, random_state=0).fit(x.reshape(-1, 1))
        order = np.argsort(gm.means_.ravel())
        doc = {
            "generator": {
                "script": "scripts/make_gmm_fixture.py",
                "numpy": np.__version__,
                "sklearn": sklearn.__version__,
                "call": "GaussianMixture(n_components=k, covariance_type='full', tol=1e-10, "
                        "max_iter=10000, n_init=10, random_state=0)",
                "seed": spec["seed"],
            },
            "truth": {"weights": spec["weights"], "means": spec["means"], "sds": spec["sds"],
                      "counts": counts.tolist()},
            "k": k,
            "x": x.tolist(),
            "weights": gm.weights_[order].tolist(),
            "means": gm.means_.ravel()[order].tolist(),
            "sds": np.sqrt(gm.covariances_.ravel()[order]).tolist(),
            "mean_log_likelihood": float(gm.score(x.reshape(-1, 1))),
            "bic": float(gm.bic(x.reshape(-1, 1))),
            "converged": bool(gm.converged_),
            "n_iter": int(gm.n_iter_),
        }
        (out / f"{name}.json").write_text(json.dumps(doc, indent=1) + "\n")
        print(name, doc["weights"], doc["means"], doc["sds"], doc["mean_log_likelihood"],
              doc["converged"], doc["n_iter"])


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "tests/fixtures")
