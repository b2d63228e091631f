"""The Python package against the command: `guvsort.analyze(path, **options)` must give
what `guvsort analyze path --flags --json` prints, on the real Shape-In files and on a
simulated series, and the same errors (as exceptions naming the file).

Needs the installed package (`pip install ./python`) and `GUVSORT_BIN`, the
`guvsort` binary to compare with; `GUVSORT_RTDC_DIR` is the real files' folder
(default: `../shared/data/rtdc` beside the repository). `tests/it/python_analyze.rs`
installs the package and runs this file in CI.

The keywords are turned into flags here by the documented rule (`area_min=5` →
`--area-min 5`, `no_pixelation_correction=True` → `--no-pixelation-correction`), not
by the package's code, so a keyword that meant something else than its flag fails.
"""

import csv
import json
import math
import os
import pathlib
import re
import subprocess

import numpy as np
import pytest

import guvsort

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = os.environ.get("GUVSORT_BIN")
RTDC_DIR = pathlib.Path(
    os.environ.get("GUVSORT_RTDC_DIR", ROOT.parent / "shared" / "data" / "rtdc")
)
REAL_FILES = sorted(RTDC_DIR.glob("*.rtdc"))

# Numbers are compared to 1e-12 relative; both sides come from the same Rust code and
# serialiser, so any difference at all is worth a look (`MAX_REL` is printed).
REL = 1e-12
MAX_REL = [0.0]

if not BIN:
    pytest.exit("GUVSORT_BIN is not set: the tests compare with the guvsort binary", 2)
if not REAL_FILES:
    pytest.exit(f"no .rtdc file in {RTDC_DIR} (GUVSORT_RTDC_DIR)", 2)

# The real files have no setup:temperature; 24 °C as in the lab's notes.
REAL_OPTIONS = [
    dict(temperature=24),
    # Looser filters: the real files hold beads and small cells (areas < 60 µm²),
    # so that events pass and populations are fitted.
    dict(temperature=24, area_min=5, max_area_ratio=3.0, max_deform=1.0),
    dict(
        temperature=24.5,
        area_min=5,
        max_area_ratio=3.0,
        max_deform=1.0,
        components=1,
        mixture="plain",
        viscosity=5.2,
    ),
]

# (file of the series, options): each option group once, on one file (a debug build
# takes 1–3 s per analysis; `test_per_event_arrays_equal_the_events_table` runs
# mixed.rtdc with components=3).
SERIES_OPTIONS = [
    ("dopc", dict(components="auto", mixture="plain", seed=7)),
    (
        "smchol",
        dict(temperature=30, flow_rate=0.12, channel_width=20, medium="CellCarrier", pixel_size=0.34),
    ),
    ("dopc", dict(area_min=80, area_max=200, max_deform=0.05, d_floor=2e-4)),
    ("smchol", dict(no_pixelation_correction=True, max_area_ratio=1.05, components=1)),
]


def flags(**options):
    out = []
    for k, v in options.items():
        flag = "--" + k.replace("_", "-")
        if v is True:
            out.append(flag)
        elif v is not None and v is not False:
            out += [flag, str(v)]
    return out


def cli(*args):
    return subprocess.run(
        [BIN, "analyze", *map(str, args)], capture_output=True, text=True, check=False
    )


def cli_error(r):
    """The message of `guvsort: error: MSG` on the command's stderr."""
    lines = [l for l in r.stderr.splitlines() if l.startswith("guvsort: error: ")]
    assert len(lines) == 1, r.stderr
    return lines[0][len("guvsort: error: ") :]


def assert_same(got, want, where="$"):
    """Equal structure, key order, types; numbers to REL."""
    if isinstance(want, dict):
        assert isinstance(got, dict), f"{where}: {got!r} is not a dict"
        assert list(got) == list(want), f"{where}: keys {list(got)} != {list(want)}"
        for k in want:
            assert_same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{where}: {got!r} != {want!r}"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same(g, w, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert isinstance(got, float), f"{where}: {got!r} is not a float"
        if want != got:
            rel = abs(got - want) / max(abs(want), abs(got))
            MAX_REL[0] = max(MAX_REL[0], rel)
            assert math.isclose(got, want, rel_tol=REL, abs_tol=0), f"{where}: {got!r} != {want!r}"
    else:
        assert type(got) is type(want) and got == want, f"{where}: {got!r} != {want!r}"


def series_entry(path, options, tmp_path):
    """`path`'s entry in the series JSON (`--summary` makes a series of one file)."""
    r = cli(path, "--json", "--summary", tmp_path / "summary.tsv", *flags(**options))
    report = json.loads(r.stdout)
    (entry,) = report["files"]
    return entry


def check_file(path, options, tmp_path):
    """analyze() on `path` with `options` against the command; returns its exit code."""
    r = cli(path, "--json", *flags(**options))
    if r.returncode == 0:
        assert_same(guvsort.analyze(path, **options), json.loads(r.stdout))
        return 0
    assert r.stdout == "", "the command prints no JSON when it fails"
    with pytest.raises(guvsort.GuvsortError) as e:
        guvsort.analyze(path, **options)
    err = e.value
    assert err.exit_code == r.returncode, (err, r.stderr)
    assert err.file == str(path)
    assert str(err).startswith(f"{path}: "), str(err)
    if r.returncode == 4:
        # The partial result is the series JSON's analysis of the file.
        assert type(err) is guvsort.NoEventsError
        entry = series_entry(path, options, tmp_path)
        assert entry["exit_code"] == 4
        assert str(err) == entry["error"] == cli_error(r)
        assert "populations" in err.analysis and err.analysis["populations"] == []
        assert_same(err.analysis, entry["analysis"])
    elif r.returncode == 3:
        assert type(err) in (guvsort.ReadError, guvsort.MetadataError), type(err)
        # The same message, with the flags written as keywords.
        msg = cli_error(r)
        for k in guvsort.ANALYZE_OPTIONS:
            msg = msg.replace("--" + k.replace("_", "-"), k)
        assert str(err) == msg
    return r.returncode


def test_real_files_equal_the_command(tmp_path):
    codes = {}
    for path in REAL_FILES:
        for i, options in enumerate(REAL_OPTIONS):
            codes[path.name, i] = check_file(path, options, tmp_path)
    print("exit codes of the command on the real files:", codes)
    # Both outcomes were compared: full analyses, and partial ones (exit 4).
    assert 0 in codes.values() and 4 in codes.values(), codes


def test_real_files_without_temperature_name_the_attribute_and_keyword(tmp_path):
    for path in REAL_FILES:
        assert check_file(path, {}, tmp_path) == 3
        with pytest.raises(guvsort.MetadataError) as e:
            guvsort.analyze(path)
        assert e.value.field == "setup:temperature"
        assert e.value.option == "temperature"
        assert "give it with temperature" in str(e.value), str(e.value)


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    d = tmp_path_factory.mktemp("series")
    for scene, n, seed in [("mixed", 400, 1), ("dopc", 300, 2), ("smchol", 300, 3)]:
        out = d / f"{scene}.rtdc"
        subprocess.run(
            [BIN, "simulate", "--scene", scene, "--events", str(n), "--seed", str(seed), "--out", str(out)],
            check=True,
            capture_output=True,
        )
    return d


def test_simulated_series_equals_the_series_json(series):
    r = cli(series, "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    assert len(report["files"]) == 3
    for entry in report["files"]:
        assert entry["exit_code"] == 0 and entry["error"] is None
        assert_same(guvsort.analyze(entry["file"]), entry["analysis"])


def test_simulated_files_with_options_equal_the_command(series, tmp_path):
    for name, options in SERIES_OPTIONS:
        assert check_file(series / f"{name}.rtdc", options, tmp_path) == 0, (name, options)


def read_events_tsv(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f, delimiter="\t"))
    return rows


FLAG_BITS = {"outside_law_range": 1, "stiff_censored": 2}


def assert_events_equal(ev, rows):
    n = len(rows)
    assert all(len(a) == n for a in ev.values()), {k: len(a) for k, a in ev.items()}
    num = lambda s: float(s) if s != "" else math.nan
    for col in ["area_um", "deform", "deform_corrected", "area_ratio", "area_msd", "pos_x", "size_x", "posterior"]:
        want = np.array([num(r[col]) for r in rows])
        assert ev[col].dtype == np.float64
        np.testing.assert_allclose(ev[col], want, rtol=REL, atol=0, equal_nan=True, err_msg=col)
    np.testing.assert_allclose(
        ev["k_direct"], [num(r["k_direct"]) for r in rows], rtol=REL, atol=0, equal_nan=True
    )
    np.testing.assert_allclose(np.exp(ev["ln_k"]), ev["k_direct"], rtol=1e-15, atol=0, equal_nan=True)
    assert ev["index"].tolist() == [int(r["index"]) for r in rows]
    assert ev["class"].tolist() == [int(r["class"]) if r["class"] else -1 for r in rows]
    assert ev["flags"].tolist() == [
        sum(FLAG_BITS[f] for f in r["flags"].split(",") if f != "-") for r in rows
    ]
    assert ev["reject"].tolist() == [r["reject"] if r["reject"] != "-" else "" for r in rows]


def test_per_event_arrays_equal_the_events_table(series, tmp_path):
    path = series / "mixed.rtdc"
    tsv = tmp_path / "events.tsv"
    r = cli(path, "--components", "3", "--events", tsv, "--json")
    assert r.returncode == 0, r.stderr
    a = guvsort.analyze(path, components=3, per_event=True)
    ev = a.pop("per_event")
    assert_same(a, json.loads(r.stdout))
    rows = read_events_tsv(tsv)
    assert len(rows) == a["events"]["total"] == 400
    assert_events_equal(ev, rows)
    # Used events have a class and a posterior; rejected ones say why.
    used = ev["reject"] == ""
    assert used.sum() == a["events"]["used"]
    assert (ev["class"][used] >= 0).all() and (ev["class"][~used] == -1).all()
    assert np.isnan(ev["posterior"][~used]).all()
    assert len(a["populations"]) == 3


def test_per_event_arrays_of_a_partial_analysis(tmp_path):
    """No event passed: the per-event values (why each was rejected) are in the error."""
    for path in REAL_FILES:
        tsv = tmp_path / "events.tsv"
        r = cli(path, "--temperature", "24", "--events", tsv)
        if r.returncode != 4:
            continue
        with pytest.raises(guvsort.NoEventsError) as e:
            guvsort.analyze(path, temperature=24, per_event=True)
        ev = e.value.analysis["per_event"]
        assert_events_equal(ev, read_events_tsv(tsv))
        assert (ev["reject"] != "").all()
        return
    pytest.fail("no real file without an event passing the default filters")


def test_broken_files_raise_read_error_naming_the_file(tmp_path):
    real = REAL_FILES[0].read_bytes()
    cases = {
        "truncated.rtdc": real[: len(real) // 2],
        "garbage.rtdc": b"\x89HDF\r\n\x1a\n" + bytes(range(256)) * 4,
        "empty.rtdc": b"",
        "bad.tsv": b"area_um\tdeform\n1.0\tnot-a-number\n",
    }
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        assert check_file(p, dict(temperature=24), tmp_path) == 3, name
        with pytest.raises(guvsort.ReadError) as e:
            guvsort.analyze(p, temperature=24)
        assert e.value.file == str(p)
        assert str(p) in str(e.value)
    with pytest.raises(guvsort.ReadError) as e:
        guvsort.analyze(tmp_path / "bad.tsv")
    assert e.value.field == "deform", e.value
    missing = tmp_path / "missing.rtdc"
    assert check_file(missing, {}, tmp_path) == 3
    with pytest.raises(guvsort.ReadError, match="No such file"):
        guvsort.analyze(missing)
    # A directory is a series for the command, not a file for analyze().
    with pytest.raises(guvsort.ReadError, match="is a directory: analyze\\(\\) takes one measurement file") as e:
        guvsort.analyze(tmp_path)
    assert (e.value.file, e.value.exit_code) == (str(tmp_path), 3)


def test_a_table_needs_its_metadata(tmp_path):
    p = tmp_path / "m.tsv"
    p.write_text("area_um\tdeform\n100\t0.01\n120\t0.012\n")
    with pytest.raises(guvsort.MetadataError) as e:
        guvsort.analyze(p)
    assert (e.value.field, e.value.option, e.value.exit_code) == ("imaging:pixel size", "pixel_size", 3)
    meta = dict(pixel_size=0.34, flow_rate=0.04, channel_width=20, medium="CellCarrierB", temperature=23.7)
    check_file(p, meta, tmp_path)
    assert guvsort.analyze(p, **meta, components=1)["events"]["total"] == 2


def test_bad_keywords_and_values():
    path = REAL_FILES[0]
    with pytest.raises(TypeError, match="'componets'.*components"):
        guvsort.analyze(path, componets=3)
    with pytest.raises(TypeError, match="'events'.*per_event=True"):
        guvsort.analyze(path, events="out.tsv")
    for key, value, words in [
        ("components", 0, "components=0 is not valid"),
        ("components", "many", "components='many' is not valid"),
        ("mixture", "fancy", "mixture='fancy' is not valid"),
        ("seed", -1, "seed=-1 is not valid"),
        ("temperature", "warm", "temperature='warm' is not valid"),
        ("no_pixelation_correction", 1, "no_pixelation_correction=1 is not valid"),
        ("area_min", True, "area_min=True is not valid"),
        ("max_area_ratio", 0.5, "max_area_ratio = 0.5 is not valid (must be ≥ 1)"),
        ("d_floor", -1e-4, "d_floor = -0.0001 is not valid (must be > 0)"),
        ("area_min", 300, "area_min = 300 is not valid (must be below area_max = 225)"),
    ]:
        with pytest.raises(ValueError) as e:
            guvsort.analyze(path, **{"temperature": 24, key: value})
        assert words in str(e.value), (key, str(e.value))
    # The command checks the same values.
    assert cli(path, "--components", "0").returncode == 2
    assert cli(path, "--max-area-ratio", "0.5").returncode == 3
    with pytest.raises(TypeError):
        guvsort.analyze(123)


def test_options_are_the_commands_flags():
    help_text = subprocess.run([BIN, "analyze", "--help"], capture_output=True, text=True, check=True).stdout
    flags_in_help = {m.replace("-", "_") for m in re.findall(r"(?<![\w-])--([a-z][a-z-]*)", help_text)}
    not_options = {"summary", "jobs", "json", "events", "plot", "export", "help"}
    assert set(guvsort.ANALYZE_OPTIONS) == flags_in_help - not_options


def test_the_module_and_its_functions_have_help():
    # help(guvsort) in a notebook: what the module does and its two functions.
    for text in (guvsort.__doc__, guvsort.analyze.__doc__, guvsort.features.__doc__):
        assert text and len(text) > 100
    assert "analyze(path" in guvsort.__doc__ and "features(contour" in guvsort.__doc__


def test_features_equal_dclab_and_the_analysis():
    dclab = pytest.importorskip("dclab")
    checked = 0
    for path in REAL_FILES:
        with dclab.new_dataset(path) as ds:
            if "contour" not in ds.features_innate:
                continue
            px = ds.config["imaging"]["pixel size"]
            a = guvsort.analyze(path, temperature=24, max_area_ratio=10, area_min=0.1, max_deform=1, per_event=True)
            ev = a["per_event"]
            for i in range(len(ds)):
                f = guvsort.features(ds["contour"][i], px)
                # dclab's values are the stored float32 ones.
                for k in ["area_um", "deform", "area_ratio", "pos_x", "size_x", "area_cvx", "area_msd"]:
                    assert math.isclose(f[k], float(ds[k][i]), rel_tol=2e-6), (path.name, i, k, f[k], ds[k][i])
                for k in ["area_um", "deform", "area_ratio", "pos_x", "size_x", "area_msd"]:
                    assert f[k] == ev[k][i], (k, i)
                checked += 1
    assert checked > 0


def test_a_dclab_export_of_features_only_gives_the_analysis_of_its_contours(series, tmp_path):
    # dclab's `export.hdf5` leaves contours out by default: the file holds features
    # only. Its stored area_um and deform (f64, as `simulate` stored them) are the
    # features of the contours, so the populations are those of the original file.
    dclab = pytest.importorskip("dclab")
    out = tmp_path / "features.rtdc"
    with dclab.new_dataset(series / "mixed.rtdc") as ds:
        ds.export.hdf5(out, features=["area_um", "deform", "area_ratio", "pos_x"])
    with dclab.new_dataset(out) as ds:
        assert "contour" not in ds.features_innate and "mask" not in ds.features_innate
    a = guvsort.analyze(out, components=3)
    want = guvsort.analyze(series / "mixed.rtdc", components=3)
    assert_same(a["populations"], want["populations"])
    assert_same(a["events"], want["events"])
    assert "stored area_um and deform" in a["warnings"][0]
    assert check_file(out, dict(components=3), tmp_path) == 0


def test_features_refuse_what_is_no_contour():
    square = [[0, 0], [10, 0], [10, 10], [0, 10]]
    f = guvsort.features(np.array(square, dtype=np.uint16), 0.5)
    assert f["area_cvx"] == 100 and f["area_um"] == 25 and f == guvsort.features(np.array(square, float), 0.5)
    for contour, words in [
        ([[0, 0], [1, 1]], "distinct point"),
        ([[0, 0], [1, 1], [2, 2]], "collinear"),
        (np.zeros((4, 3)), "(N, 2)"),
        ([[0.5, 0], [10, 0], [10, 10]], "whole pixels"),
    ]:
        with pytest.raises(ValueError) as e:
            guvsort.features(contour, 0.34)
        assert words in str(e.value), str(e.value)
    with pytest.raises(ValueError, match="pixel size"):
        guvsort.features(square, 0.0)
    # A pixel size that is no number is named (a bool is not 0 or 1 µm).
    for bad in ["0.34", True, None]:
        with pytest.raises(TypeError, match="features\\(\\): pixel_size must be a number"):
            guvsort.features(square, bad)
    assert guvsort.features(square, np.float32(0.5)) == f


def test_the_extension_is_abi3():
    import importlib.metadata
    import sys

    ext = sys.modules[guvsort.analyze.__module__].__file__
    assert ext.endswith(".abi3.so") or ext.endswith(".pyd"), ext
    assert guvsort.__version__ == importlib.metadata.version("guvsort")
