#!/usr/bin/env bash
# Side-by-side run of guvsort and its peers on one `guvsort simulate` output:
# contour/mask -> features with dclab and dcnum vs guvsort, batch Gaussian mixture with
# scikit-learn vs guvsort. Writes a markdown section (the bench report includes it).
#
# usage: scripts/peers/run_peers.sh GUVSORT_BIN OUT.md [EVENTS]
# The venv is made here (python3 -m venv) in $PEERS_VENV (default target/peers-venv).
# GUVSORT_BASELINE_BIN=PATH [GUVSORT_BASELINE_LABEL=NAME]: also time an earlier build's
# `analyze` of the 20 000-event file, in turn with this one's (before and after).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
bin="${1:?usage: run_peers.sh GUVSORT_BIN OUT.md [EVENTS]}"
out="${2:?usage: run_peers.sh GUVSORT_BIN OUT.md [EVENTS]}"
events="${3:-3000}"
venv="${PEERS_VENV:-$root/target/peers-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
# Only what the comparison needs; dcnum is optional (the script reports if it is missing).
"$venv/bin/pip" install -q --disable-pip-version-check numpy h5py hdf5plugin scikit-learn dclab >&2
"$venv/bin/pip" install -q --disable-pip-version-check dcnum >&2 || echo "dcnum did not install; its column is skipped" >&2
# One thread per library: the machine is shared and BLAS thread pools oversubscribe it.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
export HDF5_USE_FILE_LOCKING=FALSE
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$venv/bin/python" "$here/peers.py" "$bin" "$out" "$work" "$events"
