"""The loaders read only the formats' number syntax (ASCII digits, sign, decimal point,
exponent), naming the row and column of anything else; the exact-nanosecond parser
(`lie._decimal`) likewise. Rows closer than float64 seconds resolve (EuRoC, 100 ns apart)
interpolate on their exact stamps."""

import numpy as np
import pytest

from lie import SE3, SO3
from lie._decimal import decimal_ns, integer_ns
from lie.io import Trajectory, TrajectoryFileError, load_euroc, load_kitti, load_tum

TUM_ROW = ["1.5", "0", "0", "0", "0", "0", "0", "1"]
EUROC_HEADER = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n"

# Text that Python's float() or decimal.Decimal() reads but the formats do not hold.
LENIENT = [
    "1_000",  # PEP 515 underscores
    "1_0.5",
    "\u0661\u0662",  # Arabic-Indic digits ١٢
    "\uff11\uff12",  # full-width digits １２
    "1\u00a0",  # a trailing no-break space (csv fields are stripped of ASCII only)
    "\u20031",  # a leading em space
    "0x10",
    "1e",
    "e5",
    "--1",
    "1.2.3",
    "+",
    ".",
    "1e5_0",
]


def _tum(tmp_path, fields_row2):
    path = tmp_path / "t.txt"
    path.write_text("# header\n" + " ".join(TUM_ROW) + "\n" + " ".join(fields_row2) + "\n")
    return path


@pytest.mark.parametrize("text", LENIENT)
@pytest.mark.parametrize("column", [0, 3, 7])
def test_tum_refuses_non_format_numbers(tmp_path, text, column):
    row = ["2.5", "0", "0", "0", "0", "0", "0", "1"]
    row[column] = text
    # Fields are separated by ASCII blanks only: a no-break space or an em space is part
    # of the field, and refused with it.
    path = _tum(tmp_path, row)
    with pytest.raises(
        TrajectoryFileError, match=rf":3: could not read .*\(column {column + 1}\)"
    ) as err:
        load_tum(path)
    assert repr(text)[1:-1] in str(err.value) or text in str(err.value)


@pytest.mark.parametrize(
    "text", ["1_000", "\u0661\u0662", "\uff11\uff12", "1 0", "0x10", "1\u00a0"]
)
@pytest.mark.parametrize("column", [0, 2, 5])
def test_euroc_refuses_non_format_numbers(tmp_path, text, column):
    row = ["1403636579758555392", "0", "0", "0", "1", "0", "0", "0"]
    row[column] = text
    path = tmp_path / "data.csv"
    path.write_text(EUROC_HEADER + "1403636579000000000,0,0,0,1,0,0,0\n" + ",".join(row) + "\n")
    with pytest.raises(TrajectoryFileError, match=rf":3: could not read .*\(column {column + 1}\)"):
        load_euroc(path)


def test_kitti_and_times_file_refuse_non_format_numbers(tmp_path):
    poses = tmp_path / "p.txt"
    row = "1 0 0 0 0 1 0 0 0 0 1 0\n"
    poses.write_text(row + row.replace("1 0 0 0 0 1", "1 0 0 1_0 0 1", 1))
    with pytest.raises(
        TrajectoryFileError, match=r":2: could not read '1_0' as a number \(column 4\)"
    ):
        load_kitti(poses)
    poses.write_text(row + row)
    times = tmp_path / "times.txt"
    times.write_text("0.0\n1_0.5\n")
    with pytest.raises(
        TrajectoryFileError, match=r"times\.txt:2: could not read '1_0\.5' as a number \(column 1\)"
    ):
        load_kitti(poses, times)


@pytest.mark.parametrize(
    "text", ["1", "-2", "+3", "1.", ".5", "-.5e-3", "1E+2", "0.000000001", "1e5", "00012.50"]
)
def test_format_numbers_still_read(tmp_path, text):
    path = _tum(tmp_path, [text, *TUM_ROW[1:]] if text != "1.5" else TUM_ROW)
    traj = load_tum(path, duplicates="keep")
    assert traj.timestamps[-1] == float(text) or traj.timestamps[0] == float(text)


@pytest.mark.parametrize("text", ["nan", "-inf", "Infinity", "NaN", "1e999"])
def test_non_finite_words_are_non_finite_values(tmp_path, text):
    path = _tum(tmp_path, ["2.5", "0", text, "0", "0", "0", "0", "1"])
    with pytest.raises(TrajectoryFileError, match=r":3: non-finite value .* in column 3"):
        load_tum(path)


@pytest.mark.parametrize("text", ["1_000", "1_000.5", "\u0661", "\uff11.5", " 1", "1 ", "0x10"])
def test_exact_parsers_refuse_non_format_text(text):
    assert decimal_ns(text) is None
    assert integer_ns(text) is None


def test_exact_parsers_keep_the_format():
    assert decimal_ns("1305031102.175304") == 1305031102175304000
    assert decimal_ns("-0.5") == -500_000_000
    assert decimal_ns("1.5e3") == 1_500_000_000_000
    assert integer_ns("1403636579758555392") == 1403636579758555392
    assert integer_ns("1.4e9") == 1_400_000_000
    assert integer_ns("+12") == 12


# ---- rows closer than float64 seconds resolve ----------------------------------------------

BASE = 1403636579758555392
OFFSETS = [0, 100, 5_000_000, 5_000_050, 10_000_000]


def _close_rows(tmp_path):
    path = tmp_path / "data.csv"
    rows = [f"{BASE + off},{0.1 * i},{0.01 * i * i},0,1,0,0,0\n" for i, off in enumerate(OFFSETS)]
    path.write_text(EUROC_HEADER + "".join(rows))
    return load_euroc(path, duplicates="first")


def test_rows_closer_than_float_seconds_interpolate_on_exact_stamps(tmp_path):
    traj = _close_rows(tmp_path)
    assert len(traj) == 5 and np.all(np.diff(traj.stamps_ns) > 0)
    assert traj.timestamps[0] == traj.timestamps[1]  # float64 cannot tell them apart
    # At its own rows (exact stamps): each row's own pose, the close ones distinct.
    back = traj.interpolate(traj)
    np.testing.assert_allclose(back.poses.translation, traj.poses.translation, atol=1e-12)
    assert back.poses.translation[0, 0] != back.poses.translation[1, 0]
    # Halfway between rows 2 and 4 in exact time: the straight line of the positions.
    mid = Trajectory(None, traj.poses[2:3], stamps_ns=np.array([BASE + 7_500_000]))
    p = traj.interpolate(mid).poses.translation
    x2, x4 = float(traj.poses.translation[3, 0]), float(traj.poses.translation[4, 0])
    frac = 2_499_950 / 4_999_950
    np.testing.assert_allclose(float(p[0, 0]), x2 + frac * (x4 - x2), rtol=1e-9)
    # Float seconds also work (resolved to float64's ~238 ns).
    q = traj.interpolate(np.array([traj.timestamps[0] + 2.5e-3])).poses.translation
    np.testing.assert_allclose(float(q[0, 0]), 0.1 + 0.1 * 2_499_900 / 4_999_900, atol=1e-5)


def test_repeated_float_times_advice_fits_the_trajectory(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n")
    kept = load_tum(path, duplicates="keep")
    with pytest.raises(ValueError, match=r"duplicates='keep'.*load it with duplicates='first'"):
        kept.interpolate(np.array([1.5]))
    poses = SE3(SO3.identity((3,)), np.zeros((3, 3)))
    built = Trajectory(np.array([0.0, 1.0, 1.0]), poses)
    with pytest.raises(ValueError, match=r"index 2 repeats") as err:
        built.interpolate(np.array([0.5]))
    assert "duplicates=" not in str(err.value)


def test_times_given_as_text_are_refused(tmp_path):
    """numpy reads the strings "1_000" and "١٢" as numbers (Python's float rules): times
    given as arrays must be numbers."""
    poses = SE3(SO3.identity((2,)), np.zeros((2, 3)))
    for bad in (np.array(["0", "1_000"]), ["0", "\u0661\u0662"], np.array([0.0, "1"], object)):
        with pytest.raises(ValueError, match=r"^`timestamps` must be numbers \(seconds\)"):
            Trajectory(bad, poses)
    kitti = tmp_path / "p.txt"
    kitti.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n" * 2)
    with pytest.raises(ValueError, match=r"^`timestamps` must be numbers"):
        load_kitti(kitti, np.array(["0", "1_0"]))
    traj = Trajectory(np.array([0.0, 1.0]), poses)
    with pytest.raises(ValueError, match=r"^`t` must be numbers"):
        traj.interpolate(np.array(["0.5"]))
    np.testing.assert_array_equal(Trajectory([0, 1], poses).timestamps, [0.0, 1.0])
    objects = np.array([0.0, 1], object)
    np.testing.assert_array_equal(Trajectory(objects, poses).timestamps, [0.0, 1.0])
