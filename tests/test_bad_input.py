"""Bad gait and subject files give one clear InputError naming file, line/column, expectation."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from fes_mujoco.cli import main
from fes_mujoco.errors import InputError
from fes_mujoco.gait.readers import load_gait, read_gait_csv
from fes_mujoco.gait.template import TEMPLATE_FILE, fit_template, load_template
from fes_mujoco.patient.population import load_patients
from fes_mujoco.patient.subject import Subject, load_subject

HEADER = "time_s,knee_flexion_deg,thigh_angle_deg,hip_x_m,hip_y_m,grf_x_N,grf_y_N,cop_x_m"


def _good_rows(n=250, dt=0.01, period=1.2):
    rows = []
    for i in range(n):
        t = i * dt
        ph = (t % period) / period
        stance = ph < 0.6
        fz = 700 * np.sin(np.pi * ph / 0.6) + 20 if stance else 0.0
        rows.append([t, 30 + 30 * np.sin(2 * np.pi * ph), 20 * np.cos(2 * np.pi * ph),
                     1.1 * t, 0.93 + 0.02 * np.cos(4 * np.pi * ph), 0.0, fz,
                     1.1 * t + 0.1 if stance else float("nan")])
    return rows


def _write(tmp_path, rows, header=HEADER, name="gait.csv"):
    path = tmp_path / name
    lines = [header] + [",".join("" if isinstance(v, float) and np.isnan(v) else f"{v:.6g}"
                                 for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_synthetic_recording_reads_and_fits(tmp_path):
    tpl = fit_template(read_gait_csv(_write(tmp_path, _good_rows())), 70.0)
    assert tpl.stride_time == pytest.approx(1.2, abs=0.02)


def test_missing_column(tmp_path):
    path = _write(tmp_path, _good_rows(), HEADER.replace("thigh_angle_deg", "thigh_deg"))
    with pytest.raises(InputError, match=r"gait.csv, line 1: missing column 'thigh_angle_deg'"):
        read_gait_csv(path)


def test_truncated_row(tmp_path):
    path = _write(tmp_path, _good_rows())
    text = path.read_text().splitlines()
    text[-1] = text[-1].split(",", 3)[0] + ",1.0"
    path.write_text("\n".join(text))
    with pytest.raises(InputError, match=r"line 251.*truncated"):
        read_gait_csv(path)


def test_nan_where_data_is_needed(tmp_path):
    rows = _good_rows()
    rows[40][1] = float("nan")
    with pytest.raises(InputError, match=r"line 42, column 'knee_flexion_deg'.*finite"):
        read_gait_csv(_write(tmp_path, rows))


def test_infinite_value(tmp_path):
    rows = _good_rows()
    rows[10][4] = float("inf")
    path = _write(tmp_path, rows)
    with pytest.raises(InputError, match=r"line 12, column 'hip_y_m'"):
        read_gait_csv(path)


def test_non_increasing_time(tmp_path):
    rows = _good_rows()
    rows[30][0] = rows[29][0]
    with pytest.raises(InputError, match=r"line 32, column 'time'.*increasing"):
        read_gait_csv(_write(tmp_path, rows))


def test_fewer_than_one_stride(tmp_path):
    path = _write(tmp_path, _good_rows(n=80))
    with pytest.raises(InputError) as info:
        fit_template(read_gait_csv(path), 70.0)
    assert str(info.value) == (
        f"{path}, column 'grf_y_N': no complete stride: 1 right heel strike in 0.79 s; expected "
        "at least one whole stride: two right heel strikes 0.6 to 3 s apart (the vertical GRF "
        "rising through 20 N)")


def test_fewer_than_one_stride_in_opensim_files_names_the_grf_file_and_column(tmp_path):
    ik, grf = _opensim_pair(tmp_path)
    with pytest.raises(InputError, match=rf"^{grf}, column 'ground_force_vy': no complete "
                       r"stride: 0 right heel strikes in 1.99 s; expected at least one whole "
                       r"stride: two right heel strikes 0.6 to 3 s apart"):
        fit_template(load_gait(ik, grf), 70.0)


def test_radians_in_a_degree_column(tmp_path):
    rows = _good_rows()
    for r in rows:
        r[1] = np.radians(r[1])
    with pytest.raises(InputError, match=r"knee_flexion_deg.*looks like radians"):
        read_gait_csv(_write(tmp_path, rows))


def test_degrees_where_radians_expected(tmp_path):
    mot = tmp_path / "ik.mot"
    body = "\n".join(f"{i * 0.01:.2f}\t{-30 - 30 * np.sin(i / 10):.4f}\t10\t0\t0\t0.9"
                     for i in range(200))
    mot.write_text("Coordinates\ninDegrees=no\nendheader\n"
                   "time\tknee_angle_r\thip_flexion_r\tpelvis_tilt\tpelvis_tx\tpelvis_ty\n"
                   + body + "\n")
    grf = tmp_path / "grf.mot"
    grf.write_text("endheader\ntime\tground_force_vx\tground_force_vy\tground_force_px\n"
                   "0\t0\t0\t0\n3\t0\t0\t0\n")
    with pytest.raises(InputError, match=r"ik.mot, column 'knee_angle_r'.*looks like degrees"):
        load_gait(mot, grf)


def test_not_a_number_cell(tmp_path):
    rows = _good_rows()
    path = _write(tmp_path, rows)
    text = path.read_text().splitlines()
    cells = text[5].split(",")
    cells[2] = "abc"
    text[5] = ",".join(cells)
    path.write_text("\n".join(text))
    with pytest.raises(InputError, match=r"line 6, column 'thigh_angle_deg': 'abc'"):
        read_gait_csv(path)


def test_broken_template_json(tmp_path):
    path = tmp_path / "t.json"
    path.write_text('{"stride_time_s": 1.2, ')
    with pytest.raises(InputError, match=r"t.json, line 1, column 24: not valid JSON"):
        load_template(path)
    path.write_text('{"stride_time_s": 1.2, "channels": {}}')
    with pytest.raises(InputError, match=r"malformed gait template"):
        load_template(path)


@pytest.mark.parametrize("field, value, message", [
    ("mass_kg", -70.0, r"line 3, column 'mass_kg': mass_kg = -70.0 kg is not physical"),
    ("thigh_length_m", 0.0, r"column 'thigh_length_m'.*not physical"),
    ("height_m", "nan", r"column 'height_m'.*finite"),
])
def test_non_physical_subject(tmp_path, field, value, message):
    values = {"mass_kg": 70.0, "height_m": 1.75, "thigh_length_m": 0.43}
    values[field] = value
    path = tmp_path / "s.toml"
    path.write_text("[subject]\nname = 'x'\n" + "\n".join(
        f"{k} = {v}" for k, v in values.items()) + "\n")
    with pytest.raises(InputError, match=message):
        load_subject(path)


def test_subject_unknown_field_and_missing_mass(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[subject]\nmass_kg = 70\nheight_m = 1.7\nleg_mass = 3\n")
    with pytest.raises(InputError, match=r"line 4.*unknown field 'leg_mass'"):
        load_subject(path)
    path.write_text("[subject]\nheight_m = 1.7\n")
    with pytest.raises(InputError, match=r"missing field 'mass_kg'"):
        load_subject(path)


def test_segments_csv_bad_unit(tmp_path):
    path = tmp_path / "segments.csv"
    path.write_text("source,quantity,value,unit,method\ns,body_mass,72,lb,x\ns,height,1.8,m,x\n")
    with pytest.raises(InputError, match=r"line 2, column 'unit'.*'kg'"):
        load_subject(path)


def test_subject_in_code_is_validated():
    with pytest.raises(InputError, match="not physical"):
        Subject(mass_kg=0.0, height_m=1.7)


def test_cli_reports_one_line_and_exit_code(tmp_path, capsys):
    path = _write(tmp_path, _good_rows(), HEADER.replace("grf_y_N", "grf_z_N"))
    assert main(["summary", "--gait", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing column 'grf_y_N'" in err[0]


# ---- issue 15: every hostile input gets one line naming file, line/column and what was
# expected, or is read correctly
def _csv_text(rows, header=HEADER, newline="\n"):
    return newline.join([header] + [",".join("" if isinstance(v, float) and np.isnan(v)
                                             else f"{v:.6g}" for v in r) for r in rows]) + newline


def test_bom_and_crlf_are_read_correctly(tmp_path):
    plain = read_gait_csv(_write(tmp_path, _good_rows()))
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + _csv_text(_good_rows(), newline="\r\n").encode())
    rec = read_gait_csv(path)
    np.testing.assert_array_equal(rec.time, plain.time)
    np.testing.assert_array_equal(rec["knee"], plain["knee"])
    toml = tmp_path / "s.toml"
    toml.write_bytes(b"\xef\xbb\xbf[subject]\r\nmass_kg = 70\r\nheight_m = 1.75\r\n")
    assert load_subject(toml).mass_kg == 70.0


@pytest.mark.parametrize("name, where", [("gait.csv", r"line 3, column 5"),
                                         ("t.json", r"line 3, column 5"),
                                         ("s.toml", r"line 3, column 5")])
def test_non_utf8_bytes_name_line_and_column(tmp_path, name, where):
    path = tmp_path / name
    path.write_bytes(b"line one\nline two\nabcd\x80efg\n")
    load = {"gait.csv": read_gait_csv, "t.json": load_template, "s.toml": load_subject}[name]
    with pytest.raises(InputError, match=rf"{name}, {where}: byte 0x80 is not UTF-8 text; "
                       "expected a UTF-8"):
        load(path)


def test_a_nul_byte_is_a_binary_file(tmp_path):
    path = tmp_path / "gait.csv"
    path.write_bytes(_csv_text(_good_rows()).encode()[:200] + b"\x00\x00")
    with pytest.raises(InputError, match=r"gait.csv, line \d+, column \d+: a NUL byte"):
        read_gait_csv(path)


def test_header_only_csv(tmp_path):
    path = tmp_path / "gait.csv"
    path.write_text(HEADER + "\n")
    with pytest.raises(InputError, match=r"gait.csv, line 2: no data rows after the header"):
        read_gait_csv(path)


def test_duplicated_column(tmp_path):
    header = HEADER + ",knee_flexion_deg"
    rows = [r + [r[1]] for r in _good_rows()]
    with pytest.raises(InputError, match=r"gait.csv, line 1: column 'knee_flexion_deg' appears "
                       r"2 times \(fields 2, 9\); expected each column once"):
        read_gait_csv(_write(tmp_path, rows, header))


@pytest.mark.parametrize("col, value, unit", [(6, 1e308, "100000 N"), (1, 1e308, "360 degrees"),
                                               (4, -1e300, "10000 m"), (0, 1e300, "1e\\+06 s")])
def test_absurd_values_are_refused(tmp_path, col, value, unit):
    rows = _good_rows()
    rows[30][col] = value
    column = HEADER.split(",")[col]
    with pytest.raises(InputError, match=rf"line 32, column '{column}': value .* is not "
                       rf"plausible; expected \|value\| <= {unit}"):
        read_gait_csv(_write(tmp_path, rows))


def test_absurd_value_in_an_opensim_grf_file(tmp_path):
    mot = tmp_path / "ik.mot"
    body = "\n".join(f"{i * 0.01:.2f}\t{30 + 30 * np.sin(i / 10):.4f}\t10\t0\t0\t0.9"
                     for i in range(200))
    mot.write_text("Coordinates\ninDegrees=yes\nendheader\n"
                   "time\tknee_angle_r\thip_flexion_r\tpelvis_tilt\tpelvis_tx\tpelvis_ty\n"
                   + body + "\n")
    grf = tmp_path / "grf.mot"
    grf.write_text("endheader\ntime\tground_force_vx\tground_force_vy\tground_force_px\n"
                   "0\t0\t0\t0\n\n1\t0\t1e308\t0\n3\t0\t0\t0\n")
    with pytest.raises(InputError, match=r"grf.mot, line 5, column 'ground_force_vy': value "
                       r"1e\+308 is not plausible"):
        load_gait(mot, grf)


def test_a_stride_of_a_tenth_of_a_second(tmp_path):
    rec = read_gait_csv(_write(tmp_path, _good_rows(n=300, dt=0.002, period=0.1)))
    with pytest.raises(InputError, match=r"gait.csv, column 'grf_y_N': a stride from t = .* lasts "
                       r"0.1 s; expected walking strides of 0.6 to 3 s"):
        fit_template(rec, 70.0)


def _template_doc():
    return json.loads((TEMPLATE_FILE).read_text())


@pytest.mark.parametrize("change, message", [
    (lambda d: d["channels"]["knee"]["a"].pop(), r"line \d+, column 'knee': channel 'knee' has "
     r"\d+ cosine and \d+ sine coefficients; expected as many of each"),
    (lambda d: d.update(toe_off_phase=2.5), r"line \d+, column 'toe_off_phase': toe_off_phase = "
     r"2.5 is not plausible; expected a fraction of the stride from 0.3 to 0.9"),
    (lambda d: d.update(body_mass_kg=-70.0), r"column 'body_mass_kg': body_mass_kg = -70 kg is "
     r"not physical; expected 10 to 300 kg"),
    (lambda d: d.update(stride_time_s=0.1), r"stride_time_s = 0.1 s is not a walking stride; "
     r"expected 0.6 to 3 s"),
    (lambda d: d["channels"]["grf_z"]["a"].__setitem__(0, 1e308), r"column 'grf_z': channel "
     r"'grf_z' swings up to 1e\+308 N"),
    (lambda d: d["channels"]["knee"].update(a0=float("nan")), r"column 'knee': knee is nan; "
     r"expected a finite number"),
    (lambda d: d.update(speed_m_per_s="fast"), r"speed_m_per_s is 'fast'; expected a number"),
    (lambda d: d["provenance"].update(leg_length_m=-1), r"leg_length_m = -1 is not physical"),
    (lambda d: d["harmonics"].update(knee=3), r"harmonics says 3 for 'knee'"),
    (lambda d: d["channels"].pop("thigh"), r"no channel 'thigh'"),
])
def test_implausible_template_contents(tmp_path, change, message):
    doc = _template_doc()
    change(doc)
    path = tmp_path / "t.json"
    path.write_text(json.dumps(doc, indent=1))
    with pytest.raises(InputError, match=r"t.json, " + message if message.startswith("line")
                       else message):
        load_template(path)


def test_the_shipped_template_passes_its_checks():
    assert load_template().stride_time == pytest.approx(1.23, abs=0.01)


def test_deeply_nested_template_json(tmp_path):
    path = tmp_path / "t.json"
    path.write_text("[" * 200000 + "]" * 200000)
    with pytest.raises(InputError, match="nested too deeply"):
        load_template(path)


@pytest.mark.parametrize("kind", ["fifo", "device", "folder", "too big", "missing"])
def test_inputs_must_be_regular_files_under_the_limit(tmp_path, kind, monkeypatch):
    path = tmp_path / "t.json"
    if kind == "fifo":
        os.mkfifo(path)
        message = r"t.json: is a FIFO \(named pipe\), not a regular file"
    elif kind == "device":
        path.symlink_to("/dev/zero")
        message = r"t.json: is a character device, not a regular file"
    elif kind == "folder":
        path.mkdir()
        message = r"t.json: is a folder, not a regular file"
    elif kind == "too big":
        path.write_text(" " * (2 << 20))
        message = (r"t.json: larger than the 1 MB limit for a template file; expected a gait "
                   r"template .json under 1 MB \(set FES_MUJOCO_MAX_INPUT_MB")
    else:
        message = r"t.json: no such file; expected a gait template .json"
    with pytest.raises(InputError, match=message):
        load_template(path)
    if kind == "too big":
        monkeypatch.setenv("FES_MUJOCO_MAX_INPUT_MB", "4")
        with pytest.raises(InputError, match="not valid JSON"):  # read, and then judged
            load_template(path)


def test_a_partly_empty_optional_column_is_ignored_with_a_note(tmp_path, capsys):
    header = HEADER + ",grf_y_left_N,trunk_angle_deg"
    rows = [r + [float("nan") if i % 3 else 300.0, 5.0] for i, r in enumerate(_good_rows())]
    rec = read_gait_csv(_write(tmp_path, rows, header))
    assert "grf_z_left" not in rec.channels and "trunk" in rec.channels
    err = capsys.readouterr().err
    assert "note:" in err and "column 'grf_y_left_N'" in err and "ignored" in err
    assert rec.notes and "grf_y_left_N" in rec.notes[0]
    fit_template(rec, 70.0)  # and the template fits without it


def test_a_partly_empty_belt_column_falls_back_to_the_lab_frame(tmp_path):
    header = HEADER + ",hip_x_belt_m,cop_x_belt_m"
    rows = [r + [float("nan") if i == 5 else 0.5, 0.6] for i, r in enumerate(_good_rows())]
    rec = read_gait_csv(_write(tmp_path, rows, header))
    np.testing.assert_array_equal(rec["hip_x"], rec["hip_x_lab"])
    np.testing.assert_array_equal(rec["cop_x"], rec["cop_x_lab"])


def test_a_required_column_partly_empty_is_still_an_error(tmp_path):
    rows = _good_rows()
    rows[7][5] = float("nan")
    with pytest.raises(InputError, match=r"line 9, column 'grf_x_N'.*finite"):
        read_gait_csv(_write(tmp_path, rows))


def test_blank_lines_keep_line_numbers_right(tmp_path):
    rows = _good_rows()
    rows[20][1] = float("inf")
    path = _write(tmp_path, rows)
    text = path.read_text().splitlines()
    path.write_text("\n".join(text[:5] + ["", ""] + text[5:]) + "\n")
    with pytest.raises(InputError, match=r"line 24, column 'knee_flexion_deg'"):
        read_gait_csv(path)


def test_segments_csv_quantity_twice(tmp_path):
    path = tmp_path / "segments.csv"
    path.write_text("source,quantity,value,unit,method\ns,body_mass,72,kg,x\ns,height,1.8,m,x\n"
                    "s,body_mass,-5,kg,x\n")
    with pytest.raises(InputError, match=r"line 4, column 'quantity': quantity 'body_mass' "
                       r"appears twice \(lines 2 and 4\)"):
        load_subject(path)


@pytest.mark.parametrize("content, message", [
    (HEADER + "\n", "no data rows after the header"),
    (b"\xff\xfe" + HEADER.encode("utf-16-le"), "byte 0xff is not UTF-8"),
])
def test_cli_one_line_exit_2(tmp_path, capsys, content, message):
    path = tmp_path / "gait.csv"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    assert main(["summary", "--gait", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(path) in err[0]


# ---- review: errors name the file and line at fault, and the reader says what it assumed
IK_LABELS = "time\tknee_angle_r\thip_flexion_r\tpelvis_tilt\tpelvis_tx\tpelvis_ty"
GRF_LABELS = "time\tground_force_vx\tground_force_vy\tground_force_px"


def _opensim_pair(tmp_path, ik_labels=IK_LABELS, grf_labels=GRF_LABELS):
    ik = tmp_path / "ik.mot"
    ik.write_text("Coordinates\nversion=1\ninDegrees=yes\nendheader\n" + ik_labels + "\n"
                  + "\n".join(f"{i * 0.01:.2f}\t{-30 - 30 * np.sin(i / 10):.4f}\t10\t0\t0\t0.9"
                              for i in range(200)) + "\n")
    grf = tmp_path / "grf.mot"
    grf.write_text("name grf\nendheader\n" + grf_labels + "\n0\t0\t0\t0\n3\t0\t0\t0\n")
    return ik, grf


@pytest.mark.parametrize("order", [1, -1])
def test_a_missing_ik_column_names_the_ik_file_in_either_order(tmp_path, order):
    ik, grf = _opensim_pair(tmp_path, IK_LABELS.replace("knee_angle_r", "knee_r"))
    with pytest.raises(InputError) as info:
        load_gait(*[ik, grf][::order])
    assert str(info.value).startswith(f"{ik}, line 5: missing column 'knee_angle_r'; expected "
                                      "an OpenSim IK file's columns time, knee_angle_r"), info


def test_a_missing_grf_column_names_the_grf_file(tmp_path):
    ik, grf = _opensim_pair(tmp_path, grf_labels=GRF_LABELS.replace("time", "t"))
    with pytest.raises(InputError, match=rf"^{grf}, line 3: missing column 'time'; expected "
                       "an OpenSim GRF file's columns"):
        load_gait(grf, ik)


@pytest.mark.parametrize("ik_labels, grf_labels, says", [
    ("time\ta\tb\tc\td\te", "time\tx\ty\tz", "neither OpenSim coordinates nor"),
    (IK_LABELS, IK_LABELS.rsplit("\t", 2)[0], "OpenSim coordinates (an IK file)"),
])
def test_two_files_that_cannot_be_told_apart_are_both_named(tmp_path, ik_labels, grf_labels,
                                                           says):
    ik, grf = _opensim_pair(tmp_path, ik_labels, grf_labels)
    with pytest.raises(InputError) as info:
        load_gait(ik, grf)
    message = str(info.value)
    assert message.startswith("cannot tell the IK file from the GRF file: ")
    assert f"{ik} has {says}" in message and f"{grf} has " in message, message


@pytest.mark.parametrize("suffix, where", [(".csv", "line 1"), (".parquet", "schema")])
def test_a_patient_table_without_a_required_column_is_a_header_error(tmp_path, capsys, suffix,
                                                                     where):
    path = tmp_path / f"nomass{suffix}"
    if suffix == ".csv":
        path.write_text("patient,height_m\np1,1.7\np2,1.8\n")
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table({"patient": ["p1", "p2"], "height_m": [1.7, 1.8]}), path)
    message = (f"{path}, {where}: missing column 'mass_kg'; expected columns mass_kg and "
               "height_m (the subject file's required fields)")
    with pytest.raises(InputError) as info:
        load_patients(path)
    assert str(info.value) == message
    assert main(["cohort", "--patients-file", str(path), "--out", str(tmp_path / "c")]) == 2
    assert capsys.readouterr().err.strip() == f"fes-mujoco: error: {message}"


def test_a_patient_row_with_an_empty_mass_is_still_a_row_error(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("patient,mass_kg,height_m\np1,70,1.7\np2,,1.8\n")
    with pytest.raises(InputError, match=rf"^{path}, row 2, line 3, column 'mass_kg': no "
                       "mass_kg"):
        load_patients(path)


def test_ik_without_the_model_notes_the_pelvis_origin_as_hip(tmp_path, capsys):
    ik, grf = _opensim_pair(tmp_path)
    rec = load_gait(ik, grf)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"fes-mujoco: note: {ik}: the hip joint centre "
                                               "is unknown"), err
    assert "pelvis origin" in err[0] and "third --gait file" in err[0]
    assert rec.notes == [err[0].removeprefix("fes-mujoco: note: ")]


def test_ik_with_the_model_has_no_hip_note(recording_dir, capsys):
    raw = recording_dir / "raw"
    rec = load_gait(raw / "subject01_walk1_ik.mot", raw / "subject01_walk1_grf_15s.mot",
                    raw / "subject01_simbody.osim")
    assert "hip joint centre" not in capsys.readouterr().err
    assert not any("hip joint centre" in n for n in rec.notes)
