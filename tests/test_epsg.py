"""Tests of the EPSG CRS table (rectify.epsg_codes, written by tools/make_epsg_table.py) and
of rectify.georef's use of it, against GDAL/PROJ through rasterio as the independent
reference."""

import importlib.util
import random
import re
import sqlite3
from pathlib import Path

import pytest
import rasterio  # the test extra installs it: never skipped
from rasterio.crs import CRS
from rasterio.errors import CRSError

from rectify import epsg_codes
from rectify.errors import InputError
from rectify.georef import EPSG_VERSION, MAP_KINDS, Crs, epsg_kind, parse_crs

ROOT = Path(__file__).resolve().parent.parent
PROJ_DB = Path(rasterio.__file__).parent / "proj_data" / "proj.db"
SAMPLE = 300
DENSE = 11_000  # from 2000 (the first) to it, two codes in three are CRSs


def codes_of(kind):
    """Every code of a kind, expanded from the module's runs directly (not by epsg_kind)."""
    codes = []
    for run in epsg_codes.RUNS[kind].split():
        start, _, end = run.partition("-")
        codes.extend(range(int(start), int(end or start) + 1))
    return codes


ALL = {code: kind for kind in epsg_codes.RUNS for code in codes_of(kind)}


def gdal_kind(code):
    """The kind GDAL gives the CRS, from its WKT2's root keyword and coordinate system (the
    deprecated code itself, not its replacement), with its is_geographic/is_projected."""
    with rasterio.Env(OSR_USE_NON_DEPRECATED="NO"):
        crs = CRS.from_epsg(code)
        wkt = crs.to_wkt(version="WKT2_2019")
    root = re.match(r"\s*(\w+)\[", wkt).group(1)
    cs = re.search(r"\bCS\[(\w+),(\d)\]", wkt)
    shape = (root, cs.group(1).lower(), int(cs.group(2))) if cs else (root,)
    kind = {("GEOGCRS", "ellipsoidal", 2): "geographic 2D",
            ("GEOGCRS", "ellipsoidal", 3): "geographic 3D",
            ("PROJCRS", "cartesian", 2): "projected", ("PROJCRS", "cartesian", 3): "projected 3D",
            ("GEODCRS", "cartesian", 3): "geocentric"}.get(shape)
    kind = kind or {"VERTCRS": "vertical", "COMPOUNDCRS": "compound",
                    "ENGCRS": "engineering"}.get(root, f"{shape}")
    return kind, crs.is_geographic, crs.is_projected


def sample(codes, seed):
    return sorted(random.Random(seed).sample(codes, min(SAMPLE, len(codes))))


@pytest.mark.parametrize("kinds, seed", [(("geographic 2D",), 1), (("projected",), 2),
                                         (tuple(k for k in epsg_codes.RUNS
                                                if k not in MAP_KINDS), 3)],
                         ids=["geographic-2D", "projected", "other"])
def test_table_agrees_with_gdal_on_a_sample(kinds, seed):
    codes = sample([c for k in kinds for c in codes_of(k)], seed)
    wrong = []
    for code in codes:
        kind, is_geographic, is_projected = gdal_kind(code)
        if epsg_kind(code) != kind:
            wrong.append(f"EPSG:{code} is {kind} for GDAL, {epsg_kind(code)} for us")
        elif kind in MAP_KINDS:
            crs = parse_crs(f"EPSG:{code}")
            if (crs.geographic, not crs.geographic) != (is_geographic, is_projected):
                wrong.append(f"EPSG:{code}: geographic={crs.geographic}, GDAL "
                             f"is_geographic={is_geographic} is_projected={is_projected}")
        else:
            with pytest.raises(InputError, match=f"EPSG:{code} is an? {kind} CRS"):
                parse_crs(f"EPSG:{code}")
    assert not wrong, "; ".join(wrong[:10])


def gdal_has_epsg_crs(code):
    try:
        crs = CRS.from_epsg(code)
    except CRSError:
        return False
    # GDAL takes a code it lacks as an ESRI code where there is one (EPSG:102100): not EPSG's
    return crs.to_authority() == ("EPSG", str(code))


def test_codes_not_in_the_table_are_no_epsg_crs_for_gdal():
    # all of them where the CRS codes are dense (a kind missing from the table shows), and a
    # sample of the sparse rest
    rng = random.Random(4)
    sparse = [c for c in rng.sample(range(DENSE, 100_000), 2 * SAMPLE) if c not in ALL]
    codes = [c for c in range(1, DENSE) if c not in ALL] + sparse[:SAMPLE]
    assert len(sparse) >= SAMPLE
    known = [c for c in codes if gdal_has_epsg_crs(c)]
    assert not known, f"GDAL knows EPSG:{known} that the table lacks"
    for code in codes[:20]:
        with pytest.raises(InputError, match=f"EPSG:{code} is not a CRS in the EPSG dataset "
                                             f"{EPSG_VERSION}"):
            parse_crs(f"EPSG:{code}")


def test_lookup_finds_every_code_of_the_runs_and_nothing_between():
    top = max(ALL) + 2
    found = {code: epsg_kind(code) for code in range(-1, 40_000)}
    found.update({code: epsg_kind(code) for code in range(top - 1_000, top)})
    assert found == {code: ALL.get(code) for code in found}
    assert len(ALL) == sum(len(codes_of(k)) for k in epsg_codes.RUNS)  # no code in two kinds


def test_well_known_codes():
    assert parse_crs("EPSG:4152") == Crs(4152, None, True)  # NAD83(HARN): not in a short list
    assert parse_crs("epsg:25832") == Crs(25832, None, False)
    assert parse_crs("EPSG:3857") == Crs(3857, None, False)
    assert parse_crs("EPSG:2193").geographic is False  # NZGD2000 / NZTM, y before x
    assert parse_crs("EPSG:3785").geographic is False  # deprecated Web Mercator: still taken
    assert epsg_kind(4326) == "geographic 2D" and epsg_kind(6326) is None  # its datum's code


@pytest.mark.parametrize("code, kind", [
    (5703, "a vertical"), (4979, "a geographic 3D"), (4978, "a geocentric"),
    (5555, "a compound"), (9895, "a projected 3D"), (5800, "an engineering"),
])
def test_codes_a_map_cannot_be_in_are_refused_saying_what_they_are(code, kind):
    with pytest.raises(InputError, match=f"^EPSG:{code} is {kind} CRS; a map raster needs a "
                                         "projected or geographic 2D CRS$"):
        parse_crs(f"EPSG:{code}")


def test_unknown_code_is_refused_naming_it_and_the_dataset(tmp_path):
    with pytest.raises(InputError, match=r"^EPSG:999999 is not a CRS in the EPSG dataset "
                                         r"v\d+\.\d+$"):
        parse_crs(" epsg:999999 ")
    prj = tmp_path / "map.prj"
    prj.write_text("EPSG:999999\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"map\.prj: EPSG:999999 is not a CRS"):
        parse_crs(prj)


def test_a_wkt_keeps_its_own_code_unchecked():
    vertical = CRS.from_epsg(5703).to_wkt()
    assert parse_crs(vertical) == Crs(5703, vertical, None)
    made_up = 'GEOGCS["x",DATUM["y",SPHEROID["z",6378137,298.257]],AUTHORITY["EPSG","999999"]]'
    assert parse_crs(made_up) == Crs(999999, made_up, True)


def proj_db_epsg_version(path):
    with sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True) as db:
        (version,) = db.execute("SELECT value FROM metadata WHERE key = 'EPSG.VERSION'").fetchone()
    return version


def test_the_generator_writes_the_checked_in_module(tmp_path):
    theirs = proj_db_epsg_version(PROJ_DB)
    if theirs != epsg_codes.EPSG_VERSION:
        pytest.skip(f"rasterio's proj.db holds EPSG {theirs}, the checked-in table "
                    f"{epsg_codes.EPSG_VERSION}: the same module cannot come out of it")
    spec = importlib.util.spec_from_file_location("make_epsg_table",
                                                  ROOT / "tools" / "make_epsg_table.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    out = tmp_path / "epsg_codes.py"
    assert tool.main([str(PROJ_DB), "-o", str(out)]) == 0
    checked_in = (ROOT / "rectify" / "epsg_codes.py").read_text(encoding="utf-8")
    assert out.read_text(encoding="utf-8") == checked_in
    assert len(checked_in.encode()) < 40_000
    assert EPSG_VERSION == epsg_codes.EPSG_VERSION
