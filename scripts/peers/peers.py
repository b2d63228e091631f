"""guvsort vs its peers on one simulated measurement, side by side in one run.

Features: dclab (ancillary features computed from the stored contours of a copy of the
file that holds no scalar features) and dcnum (moments-based features from the masks)
against `guvsort analyze --events` (features from the contours). Mixture: scikit-learn
GaussianMixture on the same ln K values that guvsort's batch fit uses, against guvsort's
populations. Writes a markdown section with events/s and the agreement of the numbers.

usage: peers.py GUVSORT_BIN OUT.md WORKDIR EVENTS
"""
import json
import os
import platform
import subprocess
import sys
import time

import h5py
import hdf5plugin  # noqa: F401 - registers the Zstd filter (32015) guvsort writes
import numpy as np

gv, out_md, work, n_events = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
COMPONENTS = 3
lines = []
notes = []


def run(args):
    t = time.perf_counter()
    p = subprocess.run(args, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed: {p.stderr}")
    return p.stdout, dt


def spread(ts):
    """Times as "median (min–max)", in s."""
    return f"{np.median(ts):.3f} ({min(ts):.3f}–{max(ts):.3f})"


sim = os.path.join(work, "sim.rtdc")
run([gv, "simulate", "--scene", "mixed", "--events", str(n_events), "--seed", "3", "--out", sim, "--masks"])

# --- guvsort: features (+ law + mixture) from contours, then mixture alone from a table
ev_tsv = os.path.join(work, "events.tsv")
out, t_gv = run([gv, "analyze", sim, "--components", str(COMPONENTS), "--json", "--events", ev_tsv])
a = json.loads(out)
cols = open(ev_tsv).readline().rstrip("\n").split("\t")
rows = [l.rstrip("\n").split("\t") for l in open(ev_tsv).readlines()[1:]]
col = {c: i for i, c in enumerate(cols)}


def num(r, c):
    v = r[col[c]]
    return float(v) if v != "" else np.nan


gv_area = np.array([num(r, "area_um") for r in rows])
gv_deform = np.array([num(r, "deform") for r in rows])
m = a["measurement"]
table = os.path.join(work, "features.tsv")
with open(table, "w") as f:
    f.write("area_um\tdeform\tarea_ratio\n")
    for r in rows:
        if r[col["area_um"]] != "":
            f.write(f"{r[col['area_um']]}\t{r[col['deform']]}\t{r[col['area_ratio']] or 'nan'}\n")
_, t_gv_table = run([gv, "analyze", table, "--components", str(COMPONENTS), "--json", "--pixel-size", str(m["pixel_size_um"]),
                     "--flow-rate", str(m["flow_rate_ul_s"]), "--channel-width", str(m["channel_width_um"]), "--viscosity", str(m["viscosity_mpa_s"])])
_, t_gv_start = run([gv, "--version"])
# scikit-learn fits the paper's plain mixture on ln K: compare it with guvsort's plain
# mixture (the default `deconvolved` one describes the true ln K, not the measured one).
out, t_gv_plain = run([gv, "analyze", sim, "--components", str(COMPONENTS), "--json", "--mixture", "plain"])
a_plain = json.loads(out)

# The ln K values guvsort's batch mixture is fitted on: used, uncensored events.
used = [r for r in rows if r[col["reject"]] == "-" and r[col["k_direct"]] != "" and "stiff_censored" not in r[col["flags"]]]
x = np.log(np.array([float(r[col["k_direct"]]) for r in used]))

lines.append("## Peers: dclab, dcnum, scikit-learn\n")
lines.append(f"Measured by `scripts/peers/run_peers.sh` (`peers.py`) in one run on this machine: a `guvsort simulate --scene mixed --events {n_events} --seed 3 --masks` file; Python {platform.python_version()}. "
             "Times are wall clock of whole commands or calls, so the guvsort rows include process start-up and file reading "
             f"(`guvsort --version` takes {1e3 * t_gv_start:.0f} ms here).\n")
lines.append("| step | tool | events | time (s) | events/s | agreement with guvsort |")
lines.append("|---|---|---|---|---|---|")
lines.append(f"| contours → features → K → mixture → collective K | guvsort `analyze FILE.rtdc --events` | {len(rows)} | {t_gv:.3f} | {len(rows) / t_gv:.0f} | – |")
lines.append(f"| features table → K → mixture → collective K | guvsort `analyze TABLE.tsv` | {np.isfinite(gv_area).sum()} | {t_gv_table:.3f} | {np.isfinite(gv_area).sum() / t_gv_table:.0f} | – |")
lines.append(f"| contours → features → K → plain mixture → collective K | guvsort `analyze FILE.rtdc --mixture plain` | {len(rows)} | {t_gv_plain:.3f} | {len(rows) / t_gv_plain:.0f} | – |")

# --- dclab: ancillary features from the contours of a copy without scalar features
try:
    import dclab

    bare = os.path.join(work, "contours_only.rtdc")
    # Data read and written afresh (h5py's group copy of the Zstd-filtered datasets
    # crashed h5py 3.16 on close).
    with h5py.File(sim, "r") as src, h5py.File(bare, "w") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        g = dst.create_group("events")
        cg = g.create_group("contour")
        for k in src["events/contour"]:
            cg.create_dataset(k, data=np.asarray(src["events/contour"][k][:]))
        for feat in ("frame", "index", "time"):
            if feat in src["events"]:
                g.create_dataset(feat, data=np.asarray(src["events"][feat][:]))
    ds = dclab.new_dataset(bare)
    missing = [f for f in ("area_um", "deform") if f not in ds.features]
    # dclab derives area_um from a stored area_cvx and deform from a stored circ; from
    # contours alone it computes the inertia ratios, so that is what is timed here.
    t = time.perf_counter()
    ir = np.asarray(ds["inert_ratio_cvx"])
    t_dc = time.perf_counter() - t
    lines.append(f"| contours → inert_ratio_cvx (dclab's contour-based ancillary feature) | dclab {dclab.__version__} | {len(ir)} | {t_dc:.3f} | {len(ir) / t_dc:.0f} | not comparable (a different feature) |")
    notes.append(f"dclab {dclab.__version__} cannot compute {', '.join(missing)} from contours: its ancillary area_um needs a stored area_cvx and deform a stored circ; only dcnum computes them from the image data.")
    ds_full = dclab.new_dataset(sim)
    t = time.perf_counter()
    st_area, st_deform = np.asarray(ds_full["area_um"]), np.asarray(ds_full["deform"])
    t_rd = time.perf_counter() - t
    ds.close()
    ds_full.close()
    ok = np.isfinite(gv_area) & np.isfinite(st_area)
    lines.append(f"| read stored area_um, deform (written by `guvsort simulate`) | dclab {dclab.__version__} | {len(st_area)} | {t_rd:.3f} | {len(st_area) / max(t_rd, 1e-9):.0f} | max abs ΔD {np.max(np.abs(st_deform[ok] - gv_deform[ok])):.2e}, max rel ΔA {np.max(np.abs(st_area[ok] / gv_area[ok] - 1)):.2e} (file vs `analyze`) |")
except Exception as e:  # noqa: BLE001 - a peer that fails is reported, not fatal
    notes.append(f"dclab: {type(e).__name__}: {e}")

# --- dcnum: moments-based features from the masks
try:
    import dcnum
    from dcnum.feat.feat_contour import moments_based_features

    with h5py.File(sim, "r") as h:
        masks = np.asarray(h["events/mask"][:]) > 0
        px = float(h.attrs["imaging:pixel size"])
    t = time.perf_counter()
    f = moments_based_features(masks, pixel_size=px)
    t_dn = time.perf_counter() - t
    dn_area, dn_deform = np.asarray(f["area_um"]), np.asarray(f["deform"])
    ok = np.isfinite(gv_area) & np.isfinite(dn_area) & (dn_area > 0)
    dd = np.nanmax(np.abs(dn_deform[ok] - gv_deform[ok]))
    da = np.nanmax(np.abs(dn_area[ok] / gv_area[ok] - 1))
    med_d = np.nanmedian(np.abs(dn_deform[ok] - gv_deform[ok]))
    lines.append(f"| masks → area_um, deform (moments) | dcnum {dcnum.__version__} | {len(dn_area)} | {t_dn:.3f} | {len(dn_area) / t_dn:.0f} | max abs ΔD {dd:.2e} (median {med_d:.2e}), max rel ΔA {da:.2e} over {ok.sum()} events |")
except Exception as e:  # noqa: BLE001
    notes.append(f"dcnum: {type(e).__name__}: {e}")

# --- scikit-learn: the mixture on the same ln K
try:
    import sklearn
    from sklearn.mixture import GaussianMixture

    t = time.perf_counter()
    gm = GaussianMixture(n_components=COMPONENTS, n_init=10, tol=1e-6, max_iter=500, random_state=0).fit(x.reshape(-1, 1))
    t_sk = time.perf_counter() - t
    order = np.argsort(gm.means_.ravel())
    sk_means = gm.means_.ravel()[order]
    sk_w = gm.weights_[order]
    sk_sd = np.sqrt(gm.covariances_.ravel()[order])
    pops = a_plain["populations"]
    g_means = np.array([p["lnk_mean"] for p in pops])
    g_w = np.array([p["weight"] for p in pops])
    g_sd = np.array([p["lnk_sd"] for p in pops])
    lines.append(f"| mixture of {COMPONENTS} Gaussians on ln K (EM, 10 starts, tol 1e-6) | scikit-learn {sklearn.__version__} | {len(x)} | {t_sk:.3f} | {len(x) / t_sk:.0f} | max abs Δmean {np.max(np.abs(sk_means - g_means)):.2e}, Δweight {np.max(np.abs(sk_w - g_w)):.2e}, Δsd {np.max(np.abs(sk_sd - g_sd)):.2e} |")
    lines.append("")
    lines.append("| component | guvsort weight | sklearn weight | guvsort mean ln K | sklearn mean ln K | guvsort sd | sklearn sd |")
    lines.append("|---|---|---|---|---|---|---|")
    for i in range(COMPONENTS):
        lines.append(f"| {i} | {g_w[i]:.4f} | {sk_w[i]:.4f} | {g_means[i]:.4f} | {sk_means[i]:.4f} | {g_sd[i]:.4f} | {sk_sd[i]:.4f} |")
    notes.append("The components compared with scikit-learn are those of guvsort's `--mixture plain` (the paper's mixture on the measured ln K, which scikit-learn also fits); guvsort's mixture weights are over the uncensored events it fits (censored stiff events are given to the stiffest class afterwards), as are scikit-learn's here.")
except Exception as e:  # noqa: BLE001
    notes.append(f"scikit-learn: {type(e).__name__}: {e}")

# --- 20 000 events: guvsort analyze (both models), and scikit-learn at guvsort's tolerance
N_BIG = 20000
try:
    import sklearn
    from sklearn.mixture import GaussianMixture

    big = os.path.join(work, "big.rtdc")
    run([gv, "simulate", "--scene", "mixed", "--events", str(N_BIG), "--seed", "3", "--out", big])
    big_tsv = os.path.join(work, "big_events.tsv")
    # Each command 5 times, in turn with the others (the machine is shared: a
    # neighbour's burst then hits every command alike); median (min–max). With
    # GUVSORT_BASELINE_BIN (an earlier build of guvsort, GUVSORT_BASELINE_LABEL naming
    # it) the same commands of that build run in the same turns: the before and after.
    base_bin = os.environ.get("GUVSORT_BASELINE_BIN")
    base_label = os.environ.get("GUVSORT_BASELINE_LABEL", "baseline")
    BIG_REPS = 5
    def deconv_cmd(binary):
        return [binary, "analyze", big, "--components", str(COMPONENTS), "--json"]

    def plain_cmd(binary, events):
        return deconv_cmd(binary) + ["--mixture", "plain", "--events", events]

    big_cmds = {"deconv": deconv_cmd(gv), "plain": plain_cmd(gv, big_tsv)}
    if base_bin:
        big_cmds["base_deconv"] = deconv_cmd(base_bin)
        big_cmds["base_plain"] = plain_cmd(base_bin, os.path.join(work, "base_events.tsv"))
    big_times = {k: [] for k in big_cmds}
    big_out = {}
    for _ in range(BIG_REPS):
        for k, cmd in big_cmds.items():
            out, dt = run(cmd)
            big_times[k].append(dt)
            big_out[k] = json.loads(out)
    t_big, t_big_plain = spread(big_times["deconv"]), spread(big_times["plain"])
    a_big, a_big_plain = big_out["deconv"], big_out["plain"]
    bcols = open(big_tsv).readline().rstrip("\n").split("\t")
    bcol = {c: i for i, c in enumerate(bcols)}
    brows = [l.rstrip("\n").split("\t") for l in open(big_tsv).readlines()[1:]]
    xb = np.log(np.array([float(r[bcol["k_direct"]]) for r in brows
                          if r[bcol["reject"]] == "-" and r[bcol["k_direct"]] != "" and "stiff_censored" not in r[bcol["flags"]]]))
    g_ll = a_big_plain["mixture"]["log_likelihood"]
    g_big_means = [p["lnk_mean"] for p in a_big_plain["populations"]]
    sk_rows = []
    for tol, max_iter in ((1e-10, 2000), (1e-3, 100)):
        t = time.perf_counter()
        gm = GaussianMixture(n_components=COMPONENTS, n_init=10, tol=tol, max_iter=max_iter, random_state=0).fit(xb.reshape(-1, 1))
        dt = time.perf_counter() - t
        means = np.sort(gm.means_.ravel())
        sk_rows.append((tol, max_iter, dt, float(gm.score(xb.reshape(-1, 1))), means, bool(gm.converged_)))
    lines.append("")
    before = f" and the same commands of an earlier build ({base_label}) in the same turns" if base_bin else ""
    lines.append(f"**{N_BIG} events** (`guvsort simulate --scene mixed --events {N_BIG} --seed 3`, {COMPONENTS} components): `guvsort analyze` wall clock with each mixture model, median (min–max) of {BIG_REPS} runs taken in turn{before}, and scikit-learn's EM (10 starts) on the same {len(xb)} ln K values the plain mixture is fitted on, at guvsort's tolerance (1e-10 on the change of the mean log-likelihood, max 2000 iterations) and at its own default (1e-3, 100).\n")
    lines.append("| fit | time (s) | mean log-likelihood of ln K | component means of ln K | converged |")
    lines.append("|---|---|---|---|---|")
    def fmt_means(ms):
        return ", ".join(f"{m:.3f}" for m in ms)

    deconv_means = fmt_means(p["lnk_mean"] for p in a_big["populations"])
    deconv_ll = a_big["mixture"]["log_likelihood"]
    lines.append(f"| guvsort `analyze` (deconvolved, the default; whole command) | {t_big} | – (its likelihood is of D: {deconv_ll:.6f}) | {deconv_means} | {a_big['mixture']['converged']} |")
    lines.append(f"| guvsort `analyze --mixture plain` (whole command) | {t_big_plain} | {g_ll:.8f} | {fmt_means(g_big_means)} | {a_big_plain['mixture']['converged']} |")
    if base_bin:
        bd, bp = big_out["base_deconv"], big_out["base_plain"]
        d_ll = bd["mixture"]["log_likelihood"] - deconv_ll
        lines.append(f"| the same, deconvolved, at {base_label} (before) | {spread(big_times['base_deconv'])} | – (of D: {bd['mixture']['log_likelihood']:.6f}, {d_ll:+.1e} vs now) | {fmt_means(p['lnk_mean'] for p in bd['populations'])} | {bd['mixture']['converged']} |")
        lines.append(f"| the same, `--mixture plain`, at {base_label} (before) | {spread(big_times['base_plain'])} | {bp['mixture']['log_likelihood']:.8f} ({bp['mixture']['log_likelihood'] - g_ll:+.1e} vs now) | {fmt_means(p['lnk_mean'] for p in bp['populations'])} | {bp['mixture']['converged']} |")
    for tol, max_iter, dt, ll, means, conv in sk_rows:
        lines.append(f"| scikit-learn {sklearn.__version__} tol {tol:g}, max_iter {max_iter} (fit only) | {dt:.3f} | {ll:.8f} ({ll - g_ll:+.2e} vs guvsort plain) | {fmt_means(means)} | {conv} |")
except Exception as e:  # noqa: BLE001
    notes.append(f"{N_BIG}-event comparison: {type(e).__name__}: {e}")

# --- 20 000 masks, no contours: the tracing path, guvsort against dcnum
try:
    import hdf5plugin
    import dcnum
    from dcnum.feat.feat_contour import moments_based_features

    full = os.path.join(work, "masks_full.rtdc")
    run([gv, "simulate", "--scene", "mixed", "--events", str(N_BIG), "--seed", "3", "--out", full, "--masks"])
    # A copy without events/contour, the masks Zstd-compressed in the source's chunks:
    # what a Shape-In file that stores only masks looks like, so guvsort traces them.
    mfile = os.path.join(work, "masks_only.rtdc")
    with h5py.File(full, "r") as src, h5py.File(mfile, "w") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        g = dst.create_group("events")
        for k in src["events"]:
            if k in ("contour", "mask"):
                continue
            g.create_dataset(k, data=np.asarray(src["events"][k][:]))
        sm = src["events/mask"]
        dm = g.create_dataset("mask", shape=sm.shape, dtype=sm.dtype, chunks=sm.chunks,
                              **hdf5plugin.Zstd(clevel=5))
        step = sm.chunks[0]
        for i in range(0, sm.shape[0], step):
            dm[i:i + step] = sm[i:i + step]
        for k, v in sm.attrs.items():
            dm.attrs[k] = v
        shape, chunks = sm.shape, sm.chunks
    REPS = 5
    m_tsv = os.path.join(work, "masks_events.tsv")
    run([gv, "analyze", mfile, "--components", "1", "--json", "--events", m_tsv])
    mcols = open(m_tsv).readline().rstrip("\n").split("\t")
    mcol = {c: i for i, c in enumerate(mcols)}
    mrows = [l.rstrip("\n").split("\t") for l in open(m_tsv).readlines()[1:]]
    g_area = np.array([float(r[mcol["area_um"]]) if r[mcol["area_um"]] != "" else np.nan for r in mrows])
    g_def = np.array([float(r[mcol["deform"]]) if r[mcol["deform"]] != "" else np.nan for r in mrows])
    t_g, t_g1, t_read, t_feat = [], [], [], []
    one = dict(os.environ, GUVSORT_DECODE_THREADS="1")
    for _ in range(REPS):
        _, dt = run([gv, "analyze", mfile, "--components", "1", "--json"])
        t_g.append(dt)
        t = time.perf_counter()
        subprocess.run([gv, "analyze", mfile, "--components", "1", "--json"], env=one, capture_output=True, check=True)
        t_g1.append(time.perf_counter() - t)
        t = time.perf_counter()
        with h5py.File(mfile, "r") as h:
            masks = np.asarray(h["events/mask"][:]) > 0
            px = float(h.attrs["imaging:pixel size"])
        t_read.append(time.perf_counter() - t)
        t = time.perf_counter()
        f = moments_based_features(masks, pixel_size=px)
        t_feat.append(time.perf_counter() - t)
        del masks
    dn_area, dn_def = np.asarray(f["area_um"]), np.asarray(f["deform"])
    ok = np.isfinite(g_area) & np.isfinite(dn_area) & (dn_area > 0)
    med = lambda v: float(np.median(v))
    t_dn_total = [a + b for a, b in zip(t_read, t_feat)]
    lines.append("")
    lines.append(f"**{N_BIG} masks, no contours** ({shape[1]}×{shape[2]} px `uint8`, Zstd level 5 in chunks of {chunks[0]} frames, as Shape-In stores masks; the `simulate --masks` file above copied without `events/contour`, so guvsort traces every mask). Median of {REPS} runs each, guvsort and dcnum alternating.\n")
    lines.append("| step | tool | time (s), median (min–max) | events/s |")
    lines.append("|---|---|---|---|")
    lines.append(f"| masks → contours → features → K → 1-component mixture (whole command) | guvsort `analyze MASKS.rtdc --components 1` | {spread(t_g)} | {N_BIG / med(t_g):.0f} |")
    lines.append(f"| the same on one decode thread (`GUVSORT_DECODE_THREADS=1`; dcnum and h5py use one core) | guvsort | {spread(t_g1)} | {N_BIG / med(t_g1):.0f} |")
    lines.append(f"| read + decompress the masks (h5py + hdf5plugin) | h5py {h5py.__version__} | {spread(t_read)} | {N_BIG / med(t_read):.0f} |")
    lines.append(f"| masks → area_um, deform (`moments_based_features`) | dcnum {dcnum.__version__} | {spread(t_feat)} | {N_BIG / med(t_feat):.0f} |")
    lines.append(f"| read + features | h5py + dcnum | {spread(t_dn_total)} | {N_BIG / med(t_dn_total):.0f} |")
    lines.append("")
    lines.append(f"guvsort's whole command against dcnum's read + features: **{med(t_dn_total) / med(t_g):.1f}×** faster (medians; {med(t_dn_total) / med(t_g1):.1f}× on one decode thread, core for core). "
                 f"Features agree on {ok.sum()} events: max abs ΔD {np.nanmax(np.abs(dn_def[ok] - g_def[ok])):.2e} "
                 f"(median {np.nanmedian(np.abs(dn_def[ok] - g_def[ok])):.2e}), max rel ΔA {np.nanmax(np.abs(dn_area[ok] / g_area[ok] - 1)):.2e}.")
except Exception as e:  # noqa: BLE001
    notes.append(f"{N_BIG}-mask comparison: {type(e).__name__}: {e}")

if notes:
    lines.append("")
    for n in notes:
        lines.append(f"- {n}")
with open(out_md, "w") as f:
    f.write("\n".join(lines) + "\n")
print("\n".join(lines))
