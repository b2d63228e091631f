#!/usr/bin/env python3
"""Check that dclab opens an .rtdc file written by guvsort and agrees with it.

Usage: check_dclab.py FILE.rtdc

Run with a Python that has dclab, h5py, numpy and scipy. Run with one that lacks them,
and the script creates `.venv-check` next to this script (`python3 -m venv`, `pip install
dclab h5py scipy`) and re-runs itself there.

Checks (exit status 1 and a line "FAIL: ..." for every failed one, 0 when all pass):
1. `dclab.new_dataset(path)` opens the file; its event count is `experiment:event
   count` and the length of every feature.
2. dclab's integrity checker (`dclab.rtdc_dataset.check.check_dataset`) reports no
   violation (alerts and info are printed).
3. The contours dclab returns equal the `events/contour/<i>` datasets read with h5py.
4. Features recomputed here independently of guvsort from those contours (scipy's convex
   hull) equal the stored ones: `area_msd` (shoelace), `area_cvx`, `area_um`, `deform`
   (1 - 2 sqrt(pi A_hull)/P_hull), `area_ratio`, `size_x`, `size_y`; and dclab's own
   ancillary `volume` (computed from the contour) is finite and positive.
5. With masks: dclab's own contour tracer (`dclab.features.contour.get_contour`) finds
   the same boundary pixels in each mask as the stored contour (for a mask cut by the
   ROI edge, where skimage leaves the contour open, a subset of them; for 1-2 pixel or
   line masks dclab finds none, which is accepted when the stored contour is
   degenerate too).
Events whose contour has fewer than 3 distinct or only collinear points are skipped in
4 (their stored features are NaN, which is checked).
"""
import os
import pathlib
import subprocess
import sys


def ensure_env():
    try:
        import dclab  # noqa: F401
        import h5py  # noqa: F401
        import numpy  # noqa: F401
        import scipy  # noqa: F401
        return
    except ImportError:
        pass
    venv = pathlib.Path(__file__).resolve().parent / ".venv-check"
    py = venv / "bin" / "python"
    if os.environ.get("GUVSORT_CHECK_REEXEC"):
        sys.exit("FAIL: dclab/h5py/scipy missing even in " + str(venv))
    if not py.exists():
        subprocess.check_call([sys.executable, "-m", "venv", str(venv)])
        subprocess.check_call([str(py), "-m", "pip", "install", "-q", "dclab", "h5py", "scipy"])
    env = dict(os.environ, GUVSORT_CHECK_REEXEC="1")
    os.execve(str(py), [str(py), __file__] + sys.argv[1:], env)


def hull_features(xy):
    import numpy as np
    from scipy.spatial import ConvexHull, QhullError
    pts = np.unique(xy, axis=0)
    if len(pts) < 3:
        return None
    try:
        h = ConvexHull(pts)
    except QhullError:
        return None
    hp = pts[h.vertices]  # counter-clockwise
    a_cvx = h.volume  # 2-D: area
    p_cvx = np.sum(np.hypot(*(np.roll(hp, -1, axis=0) - hp).T))
    x, y = xy[:, 0].astype(float), xy[:, 1].astype(float)
    a_msd = 0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return a_cvx, p_cvx, a_msd


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    ensure_env()
    import dclab
    import h5py
    import numpy as np
    from dclab.rtdc_dataset.check import check_dataset

    path = sys.argv[1]
    fails = []

    def fail(msg):
        fails.append(msg)
        print("FAIL: " + msg)

    ds = dclab.new_dataset(path)
    n = len(ds)
    print(f"dclab {dclab.__version__}: {path}: {n} events")
    print("features (innate):", ", ".join(sorted(ds.features_innate)))
    print("user config:", dict(ds.config["user"]) if "user" in ds.config else {})
    with h5py.File(path, "r", locking=False) as h5:
        n_attr = int(h5.attrs["experiment:event count"])
        if n_attr != n:
            fail(f"event count attribute {n_attr} != dclab's {n}")
        for feat in ds.features_innate:
            if feat in ("contour", "mask"):
                m = len(h5["events"][feat])
            else:
                m = len(ds[feat])
            if m != n:
                fail(f"feature {feat} has {m} events, not {n}")

        viol, aler, info = check_dataset(path)
        for v in viol:
            fail("integrity violation: " + v)
        for a in aler:
            print("alert:", a)
        for i in info:
            print("info:", i)

        if "contour" not in ds.features_innate:
            fail("no contour feature")
        else:
            px = ds.config["imaging"]["pixel size"]
            worst = {}
            skipped = 0
            regular = []
            for i in range(n):
                c_dclab = np.asarray(ds["contour"][i])
                c_h5 = h5[f"events/contour/{i}"][:]
                if c_dclab.shape != c_h5.shape or not np.array_equal(c_dclab, c_h5):
                    fail(f"event {i}: dclab's contour differs from events/contour/{i}")
                    continue
                hf = hull_features(c_h5)
                if hf is None or hf[2] == 0:
                    skipped += 1
                    if "deform" in ds.features_innate and np.isfinite(ds["deform"][i]):
                        fail(f"event {i}: degenerate contour but a finite stored deform")
                    continue
                a_cvx, p_cvx, a_msd = hf
                if len(c_h5) >= 4:
                    regular.append(i)
                want = {
                    "area_cvx": a_cvx,
                    "area_msd": a_msd,
                    "area_um": a_cvx * px * px,
                    "deform": 1 - 2 * np.sqrt(np.pi * a_cvx) / p_cvx,
                    "area_ratio": a_cvx / a_msd,
                    "size_x": (c_h5[:, 0].max() - c_h5[:, 0].min() + 1) * px,
                    "size_y": (c_h5[:, 1].max() - c_h5[:, 1].min() + 1) * px,
                }
                for feat, w in want.items():
                    if feat in ds.features_innate:
                        err = abs(float(ds[feat][i]) - w)
                        worst[feat] = max(worst.get(feat, 0.0), err)
                        if not err <= 1e-9 * max(1.0, abs(w)):
                            fail(f"event {i}: stored {feat} = {ds[feat][i]!r}, recomputed {w!r}")
            print(f"recomputed features on {n - skipped} events ({skipped} degenerate skipped); "
                  "max abs difference:", {k: f"{v:.2e}" for k, v in worst.items()})
            if regular and "pos_x" in ds.features_innate:
                # dclab's own volume (rotation of the contour about the flow axis), per
                # regular event: dclab's vectorised ancillary fails on 1-point contours.
                from dclab.features.volume import get_volume
                vol = np.array([get_volume(np.asarray(ds["contour"][i]), ds["pos_x"][i],
                                           ds["pos_y"][i], px) for i in regular])
                ok = np.isfinite(vol) & (vol > 0)
                print(f"dclab volume (from contours): median {np.nanmedian(vol):.1f} um^3, "
                      f"{int(ok.sum())} of {len(regular)} regular events finite and positive")
                if ok.sum() < len(regular):
                    fail(f"dclab's volume is finite and positive for only {int(ok.sum())} of "
                         f"{len(regular)} regular events (contour orientation?)")

        if "mask" in ds.features_innate:
            from dclab.features.contour import get_contour, NoValidContourFoundError
            bad = 0
            checked = 0
            border = 0
            for i in range(n):
                m = np.asarray(ds["mask"][i])
                if not m.any():
                    continue
                try:
                    cc = get_contour(m)
                except (Exception, NoValidContourFoundError) as e:  # noqa: BLE001
                    if hull_features(h5[f"events/contour/{i}"][:]) is None:
                        # 1-2 pixels or a line: dclab's tracer finds no contour either
                        print(f"event {i}: degenerate mask, dclab: {e}")
                    else:
                        fail(f"event {i}: dclab cannot trace the mask: {e}")
                    continue
                checked += 1
                a = {tuple(p) for p in np.asarray(cc).reshape(-1, 2)}
                b = {tuple(p) for p in h5[f"events/contour/{i}"][:]}
                touches = m[0, :].any() or m[-1, :].any() or m[:, 0].any() or m[:, -1].any()
                if touches and a <= b:
                    # skimage (dclab's tracer) leaves a blob cut by the ROI edge open; the
                    # stored contour also runs along the edge: dclab's points are a subset.
                    border += 1
                elif a != b:
                    bad += 1
                    if bad <= 5:
                        fail(f"event {i}: dclab's mask contour ({len(a)} px) differs from the "
                             f"stored one ({len(b)} px): {len(a ^ b)} differing")
            print(f"masks: dclab's tracer agrees with the stored contour on {checked - bad} of {checked}"
                  f" ({border} cut by the ROI edge: dclab's open contour is a subset of the stored one)")
            if bad > 5:
                fail(f"{bad} masks disagree in total")

    if fails:
        print(f"{len(fails)} check(s) failed")
        sys.exit(1)
    print("OK: all checks passed")


if __name__ == "__main__":
    main()
