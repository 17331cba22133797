"""The dependency-free training logs: TFRecord framing, the Event encoding, CSV resume."""

from __future__ import annotations

import csv
import math
import os
import re
import socket
import struct
import time

import pytest

from crowdnav_mz import runlog
from crowdnav_mz.runlog import CSVLogger, TensorBoardWriter, read_events, truncate_csv_after

# A file written by TensorBoard 2.22's own EventFileWriter (protobuf 7): its file_version event
# (with a source_metadata field we do not know), an Event with a simple_value, and two TF2-style
# scalar summaries from `tensorboard.plugins.scalar.summary_v2.scalar_pb` (a tensor value).
TENSORBOARD_FILE_HEX = (
    "4800000000000000fe92489d0916fadffc95c7da411a0d627261696e2e4576656e743a32522e0a2c74656e73"
    "6f72626f6172642e73756d6d6172792e7772697465722e6576656e745f66696c655f777269746572f063a956"
    "1e00000000000000d9dc123209000000000000244010032a110a0f0a08612f73696d706c65150000c03fcea7"
    "c9413200000000000000241956ec09000000000000264010042a250a230a08622f74656e736f72420a080112"
    "002a04000020404a0b0a090a077363616c61727324b157af420000000000000079f36eaa0900000000000028"
    "4010feffffffffffffffff012a2c0a2a0a0f632f74656e736f725f646f75626c65420a080112002a04cdcccc"
    "3d4a0b0a090a077363616c61727368c52e0f"
)
# The data of one Event serialized by protobuf: one-element tensors stored in float_val,
# double_val, int_val and int64_val, then a two-element tensor and a string tensor (not scalars).
PROTOBUF_TENSOR_EVENT_HEX = (
    "09000000000000144010092a6d0a0d0a0166420808012a04000020400a110a0164420c080232089a99999999"
    "99b93f0a130a0169420e08033a0af9ffffffffffffffff010a0f0a0171420a080952068080808080200a130a"
    "0374776f420c08012a080000803f000000400a0e0a04746578744206080742026869"
)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def _write(path, blob: bytes):
    path.write_bytes(blob)
    return path


def _records(blob: bytes) -> list[tuple[int, bytes]]:
    """Split TFRecord framing without checking it: (byte offset, data) of each record."""
    records, offset = [], 0
    while offset < len(blob):
        (length,) = struct.unpack("<Q", blob[offset : offset + 8])
        records.append((offset, blob[offset + 12 : offset + 12 + length]))
        offset += 12 + length + 4
    return records


# --- CRC and framing -------------------------------------------------------------------------


def test_crc32c_standard_vectors():
    assert runlog.crc32c(b"123456789") == 0xE3069283
    assert runlog.crc32c(b"") == 0
    assert runlog.crc32c(bytes(32)) == 0x8A9136AA  # RFC 3720 B.4: 32 zero bytes


def test_masked_crc_formula():
    crc = runlog.crc32c(b"abc")
    assert runlog._masked_crc32c(b"abc") == (((crc >> 15) | (crc << 17)) + 0xA282EAD8) % 2**32


def test_varint_of_negative_step_is_ten_bytes():
    assert runlog._varint(-1) == b"\xff" * 9 + b"\x01"
    assert runlog._varint(300) == b"\xac\x02"


# --- TensorBoardWriter and read_events -------------------------------------------------------


def test_file_name_and_first_record_is_file_version(tmp_path):
    with TensorBoardWriter(tmp_path / "run" / "tb", filename_suffix=".train") as writer:
        writer.add_scalar("charts/sps", 10.0, 1)
    assert writer.path.parent == tmp_path / "run" / "tb"
    host = re.escape(socket.gethostname())
    pattern = rf"events\.out\.tfevents\.\d+\.{host}\.{os.getpid()}\.train"
    assert re.fullmatch(pattern, writer.path.name)
    events = read_events(writer.path)
    assert events[0]["file_version"] == "brain.Event:2" and events[0]["scalars"] == {}
    assert events[1]["file_version"] is None and events[1]["scalars"] == {"charts/sps": 10.0}


def test_two_writers_in_one_second_get_two_files(tmp_path):
    with TensorBoardWriter(tmp_path) as first, TensorBoardWriter(tmp_path) as second:
        first.add_scalar("a", 1.0, 0)
        second.add_scalar("a", 2.0, 0)
    assert first.path != second.path
    assert read_events(first.path)[1]["scalars"] == {"a": 1.0}
    assert read_events(second.path)[1]["scalars"] == {"a": 2.0}


def test_scalars_round_trip(tmp_path):
    logged = [
        ("charts/episodic_return", 1.5, 0, 100.25),
        ("losses/td_loss", -0.125, -7, 101.0),
        ("eval/успех ✓", 3.0, 2**63 - 1, 102.0),
        ("charts/nan", math.nan, -(2**63), 103.0),
        ("charts/inf", math.inf, 2**40, 104.0),
        ("charts/-inf", -math.inf, 5, 105.0),
        ("charts/too_big_for_float32", 1e39, 6, 106.0),
    ]
    with TensorBoardWriter(tmp_path) as writer:
        for tag, value, step, wall_time in logged:
            writer.add_scalar(tag, value, step, wall_time=wall_time)
        writer.add_scalars({"a/x": 0.5, "a/y": 2.0, "a/z": math.nan}, step=9, wall_time=107.0)
    events = read_events(writer.path)
    assert len(events) == 1 + len(logged) + 1
    for event, (tag, value, step, wall_time) in zip(events[1:], logged):
        assert (event["step"], event["wall_time"]) == (step, wall_time)
        assert list(event["scalars"]) == [tag]
        expected = math.inf if value == 1e39 else struct.unpack("<f", struct.pack("<f", value))[0]
        assert _same(event["scalars"][tag], expected)
    many = events[-1]
    assert (many["step"], many["wall_time"]) == (9, 107.0)
    assert list(many["scalars"]) == ["a/x", "a/y", "a/z"] and math.isnan(many["scalars"]["a/z"])


def test_default_wall_time_is_now_and_values_may_be_numpy(tmp_path):
    np = pytest.importorskip("numpy")
    before = time.time()
    with TensorBoardWriter(tmp_path) as writer:
        writer.add_scalar("a", np.float32(0.25), np.int64(3))
    event = read_events(writer.path)[1]
    assert event["step"] == 3 and event["scalars"] == {"a": 0.25}
    assert before <= event["wall_time"] <= time.time()


def test_writer_rejects_bad_input_and_closed_use(tmp_path):
    writer = TensorBoardWriter(tmp_path)
    with pytest.raises(ValueError, match="int64"):
        writer.add_scalar("a", 1.0, 2**63)
    with pytest.raises(ValueError, match="tag"):
        writer.add_scalar("", 1.0, 0)
    writer.close()
    writer.close()
    with pytest.raises(ValueError, match="closed"):
        writer.add_scalar("a", 1.0, 0)


def test_flush_makes_records_readable_while_open(tmp_path):
    writer = TensorBoardWriter(tmp_path, flush_secs=3600.0)
    writer.add_scalar("a", 1.0, 1)
    writer.flush()
    assert read_events(writer.path)[-1]["scalars"] == {"a": 1.0}
    writer.close()


def _three_record_file(tmp_path):
    with TensorBoardWriter(tmp_path) as writer:
        writer.add_scalar("a", 1.0, 1, wall_time=1.0)
        writer.add_scalar("b", 2.0, 2, wall_time=2.0)
    blob = writer.path.read_bytes()
    offsets = [offset for offset, _ in _records(blob)]
    assert len(offsets) == 3
    return writer.path, blob, offsets


def test_corrupt_data_byte_names_the_record_offset(tmp_path):
    path, blob, (_, second, _) = _three_record_file(tmp_path)
    corrupt = bytearray(blob)
    corrupt[second + 12 + 3] ^= 0x01
    _write(path, bytes(corrupt))
    with pytest.raises(ValueError, match=rf"corrupt record data .* offset {second}\b"):
        read_events(path)


def test_corrupt_length_byte_names_the_record_offset(tmp_path):
    path, blob, (_, second, _) = _three_record_file(tmp_path)
    corrupt = bytearray(blob)
    corrupt[second + 1] ^= 0x40
    _write(path, bytes(corrupt))
    with pytest.raises(ValueError, match=rf"corrupt record length .* offset {second}\b"):
        read_events(path)


def test_corrupt_data_crc_names_the_record_offset(tmp_path):
    path, blob, (_, _, last) = _three_record_file(tmp_path)
    corrupt = bytearray(blob)
    corrupt[-1] ^= 0xFF
    _write(path, bytes(corrupt))
    with pytest.raises(ValueError, match=rf"corrupt record data .* offset {last}$"):
        read_events(path)


@pytest.mark.parametrize("cut", [1, 4, 11, 12, 20])
def test_truncated_file_raises(tmp_path, cut):
    path, blob, (_, _, last) = _three_record_file(tmp_path)
    _write(path, blob[:-cut])
    with pytest.raises(ValueError, match=rf"truncated record at byte offset {last}\b"):
        read_events(path)


@pytest.mark.parametrize("cut", [1, 11])
def test_truncated_header_raises(tmp_path, cut):
    path, blob, (_, _, last) = _three_record_file(tmp_path)
    _write(path, blob[: last + 12 - cut])
    with pytest.raises(ValueError, match=rf"truncated record header at byte offset {last}$"):
        read_events(path)


def test_empty_file_has_no_events(tmp_path):
    assert read_events(_write(tmp_path / "events.out.tfevents.0", b"")) == []


def test_reads_a_file_written_by_tensorboard(tmp_path):
    path = _write(tmp_path / "events.out.tfevents.1.host", bytes.fromhex(TENSORBOARD_FILE_HEX))
    events = read_events(path)
    assert events[0]["file_version"] == "brain.Event:2" and events[0]["scalars"] == {}
    assert [(e["wall_time"], e["step"], e["scalars"]) for e in events[1:]] == [
        (10.0, 3, {"a/simple": 1.5}),
        (11.0, 4, {"b/tensor": 2.5}),
        (12.0, -2, {"c/tensor_double": struct.unpack("<f", struct.pack("<f", 0.1))[0]}),
    ]


def test_reads_one_element_tensors_in_every_numeric_field(tmp_path):
    data = bytes.fromhex(PROTOBUF_TENSOR_EVENT_HEX)
    path = _write(tmp_path / "events.out.tfevents.2.host", runlog._frame_record(data))
    (event,) = read_events(path)
    assert (event["wall_time"], event["step"]) == (5.0, 9)
    assert event["scalars"] == {"f": 2.5, "d": 0.1, "i": -7.0, "q": float(1 << 40)}


def test_our_encoding_and_framing_match_tensorboards_bytes():
    blob = bytes.fromhex(TENSORBOARD_FILE_HEX)
    offset, data = _records(blob)[1]  # protobuf's Event(wall_time=10, step=3, a/simple=1.5)
    assert runlog._encode_event(10.0, 3, scalars={"a/simple": 1.5}) == data
    assert runlog._frame_record(data) == blob[offset : offset + 12 + len(data) + 4]


def test_tensorboard_event_accumulator_reads_our_file(tmp_path):
    event_accumulator = pytest.importorskip(
        "tensorboard.backend.event_processing.event_accumulator"
    )
    with TensorBoardWriter(tmp_path) as writer:
        for step in range(3):
            writer.add_scalars({"charts/x": step * 0.5, "eval/ü": -1.0}, step, wall_time=step)
        writer.add_scalar("charts/x", math.nan, -4, wall_time=9.0)
    accumulator = event_accumulator.EventAccumulator(str(tmp_path))
    accumulator.Reload()
    assert set(accumulator.Tags()["scalars"]) == {"charts/x", "eval/ü"}
    xs = accumulator.Scalars("charts/x")
    assert [(e.wall_time, e.step) for e in xs] == [(0.0, 0), (1.0, 1), (2.0, 2), (9.0, -4)]
    assert [e.value for e in xs[:3]] == [0.0, 0.5, 1.0] and math.isnan(xs[3].value)


# --- CSV -------------------------------------------------------------------------------------


def _rows(path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as file:
        return list(csv.DictReader(file))


def test_csv_header_first_and_missing_keys_empty(tmp_path):
    path = tmp_path / "logs" / "progress.csv"
    with CSVLogger(path, ["global_step", "charts/return", "losses/loss"]) as logger:
        assert path.read_text() == "global_step,charts/return,losses/loss\n"
        logger.log({"global_step": 1, "charts/return": 0.5, "losses/loss": 2.0})
        logger.log({"global_step": 2, "losses/loss": 1.0})
        assert len(_rows(path)) == 2  # flushed while still open
    assert _rows(path) == [
        {"global_step": "1", "charts/return": "0.5", "losses/loss": "2.0"},
        {"global_step": "2", "charts/return": "", "losses/loss": "1.0"},
    ]


def test_csv_unknown_keys_are_errors_naming_them(tmp_path):
    with CSVLogger(tmp_path / "p.csv", ["step"]) as logger:
        with pytest.raises(ValueError, match=r"\['lost', 'typo'\]"):
            logger.log({"step": 1, "lost": 2, "typo": 3})
    assert _rows(tmp_path / "p.csv") == []


def test_csv_columns_from_first_row_without_fieldnames(tmp_path):
    path = tmp_path / "p.csv"
    with CSVLogger(path) as logger:
        logger.log({"step": 1, "value": "a,b \"quoted\""})
        with pytest.raises(ValueError, match="new"):
            logger.log({"step": 2, "new": 1})
    assert _rows(path) == [{"step": "1", "value": 'a,b "quoted"'}]


def test_csv_without_append_replaces_the_file(tmp_path):
    path = tmp_path / "p.csv"
    with CSVLogger(path, ["step"]) as logger:
        logger.log({"step": 1})
    with CSVLogger(path, ["step", "x"]) as logger:
        logger.log({"step": 5, "x": 1})
    assert _rows(path) == [{"step": "5", "x": "1"}]


def test_csv_append_keeps_rows_and_reuses_header(tmp_path):
    path = tmp_path / "p.csv"
    with CSVLogger(path, ["step", "x"]) as logger:
        logger.log({"step": 1, "x": 10})
    with CSVLogger(path, append=True) as logger:
        assert logger.fieldnames == ["step", "x"]
        logger.log({"step": 2, "x": 20})
    with CSVLogger(path, ["x", "step"], append=True) as logger:  # same columns, other order
        logger.log({"step": 3, "x": 30})
    assert path.read_text().count("step") == 1
    assert [row["step"] for row in _rows(path)] == ["1", "2", "3"]
    assert [row["x"] for row in _rows(path)] == ["10", "20", "30"]


def test_csv_append_header_mismatch_names_the_difference(tmp_path):
    path = tmp_path / "p.csv"
    with CSVLogger(path, ["step", "x"]) as logger:
        logger.log({"step": 1, "x": 10})
    with pytest.raises(ValueError, match=r"not in the file: \['y'\]; only in the file: \['x'\]"):
        CSVLogger(path, ["step", "y"], append=True)
    assert _rows(path) == [{"step": "1", "x": "10"}]  # left untouched


def test_csv_append_to_missing_or_empty_file_starts_it(tmp_path):
    with CSVLogger(tmp_path / "new.csv", ["step"], append=True) as logger:
        logger.log({"step": 1})
    assert _rows(tmp_path / "new.csv") == [{"step": "1"}]
    (tmp_path / "empty.csv").write_text("")
    with CSVLogger(tmp_path / "empty.csv", ["step"], append=True) as logger:
        logger.log({"step": 1})
    assert _rows(tmp_path / "empty.csv") == [{"step": "1"}]


def test_csv_append_after_unfinished_last_line_starts_a_new_line(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("step,x\n1,10\n2,2")
    with CSVLogger(path, append=True) as logger:
        logger.log({"step": 3, "x": 30})
    assert path.read_text() == "step,x\n1,10\n2,2\n3,30\n"


def test_csv_closed_logger_refuses_rows(tmp_path):
    logger = CSVLogger(tmp_path / "p.csv", ["step"])
    logger.close()
    logger.close()
    with pytest.raises(ValueError, match="closed"):
        logger.log({"step": 1})


def test_truncate_csv_after_drops_rows_after_the_checkpoint(tmp_path):
    path = tmp_path / "p.csv"
    with CSVLogger(path, ["global_step", "note"]) as logger:
        for step in (100, 200, 300, 400, 250):
            logger.log({"global_step": step, "note": f"row, {step}"})
    os.chmod(path, 0o644)
    truncate_csv_after(path, "global_step", 250)
    assert [(r["global_step"], r["note"]) for r in _rows(path)] == [
        ("100", "row, 100"),
        ("200", "row, 200"),
        ("250", "row, 250"),
    ]
    assert os.stat(path).st_mode & 0o777 == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]  # no temporary file left
    with CSVLogger(path, ["global_step", "note"], append=True) as logger:  # the resume
        logger.log({"global_step": 300, "note": "resumed"})
    assert [r["global_step"] for r in _rows(path)] == ["100", "200", "250", "300"]


def test_truncate_csv_after_errors_leave_the_file_untouched(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("global_step,x\n1,2\n,3\n5,6\n")
    with pytest.raises(ValueError, match="step"):
        truncate_csv_after(path, "step", 1)
    with pytest.raises(ValueError, match="line 3"):
        truncate_csv_after(path, "global_step", 1)
    assert path.read_text() == "global_step,x\n1,2\n,3\n5,6\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]


def test_truncate_csv_after_on_header_only_file(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("global_step\n")
    truncate_csv_after(path, "global_step", 0)
    assert path.read_text() == "global_step\n"


def test_run_dir_and_resume_option_checks(tmp_path):
    from pathlib import Path

    out = runlog.prepare_run_dir(tmp_path / "run", resume=False)
    assert out.is_dir()
    (out / "x.csv").write_text("a\n")
    with pytest.raises(FileExistsError, match="not empty; pass --resume"):
        runlog.prepare_run_dir(out, resume=False)
    assert runlog.prepare_run_dir(out, resume=True) == Path(out)
    runlog.check_resume_options({"a": 1}, {"a": 1}, out)
    with pytest.raises(ValueError, match=r"different options \(a, b\)"):
        runlog.check_resume_options({"a": 1, "b": 2}, {"a": 2}, out)
    saved = {"options": {"lr": 1}, "model": {"E": 2}}
    with pytest.raises(ValueError, match=r"\(model/train config\)"):
        runlog.check_resume_options(saved, {"options": {"lr": 1}, "model": {"E": 8}}, out,
                                    "options", "model/train config")
    with pytest.raises(ValueError, match=r"\(lr\)"):
        runlog.check_resume_options(saved, {"options": {"lr": 2}, "model": {"E": 2}}, out, "options")


# --- resume: purging the event files, stale temporaries, --out that is a file -----------------


def _scalar_events(path):
    return [(e["step"], e["scalars"]) for e in read_events(path) if e["scalars"]]


def test_truncate_events_after_drops_later_steps_and_a_cut_last_record(tmp_path):
    with TensorBoardWriter(tmp_path, filename_suffix=".from0") as first:
        for step in range(1, 6):
            first.add_scalars({"a": float(step), "b": -float(step)}, step)
    with TensorBoardWriter(tmp_path, filename_suffix=".from3") as second:
        second.add_scalar("a", 40.0, 4)
    blob = first.path.read_bytes()
    cut_record = runlog._frame_record(runlog._encode_event(1.0, 6, scalars={"a": 6.0}))[:-3]
    first.path.write_bytes(blob + cut_record)
    runlog.truncate_events_after(tmp_path, 3)
    assert _scalar_events(first.path) == [(s, {"a": float(s), "b": -float(s)}) for s in (1, 2, 3)]
    assert read_events(first.path)[0]["file_version"] == runlog.FILE_VERSION
    assert _scalar_events(second.path) == []              # only its header is left
    inodes = [p.stat().st_ino for p in (first.path, second.path)]
    runlog.truncate_events_after(tmp_path, 3)              # nothing more to drop: no rewrite
    assert [p.stat().st_ino for p in (first.path, second.path)] == inodes
    assert not list(tmp_path.glob("*.tmp"))
    runlog.truncate_events_after(tmp_path / "missing", 0)  # no tb/ yet: nothing to do


def test_truncate_events_after_refuses_a_corrupt_file_and_leaves_it(tmp_path):
    with TensorBoardWriter(tmp_path) as writer:
        writer.add_scalar("a", 1.0, 1)
        writer.add_scalar("a", 2.0, 2)
    corrupt = bytearray(writer.path.read_bytes())
    corrupt[-1] ^= 0xFF
    writer.path.write_bytes(bytes(corrupt))
    with pytest.raises(ValueError, match="corrupt record data"):
        runlog.truncate_events_after(tmp_path, 1)
    assert writer.path.read_bytes() == bytes(corrupt)


def test_prepare_run_dir_refuses_a_file_and_removes_stale_temporaries_on_resume(tmp_path):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    with pytest.raises(FileExistsError, match="notes.txt' is a file, not a directory"):
        runlog.prepare_run_dir(a_file, resume=True)
    with pytest.raises(FileExistsError, match="cannot create output directory .*notes.txt/run"):
        runlog.prepare_run_dir(a_file / "run", resume=False)
    out = runlog.prepare_run_dir(tmp_path / "run", resume=False)
    (out / "tb").mkdir()
    keep = [out / "train.csv", out / "notes.tmp.txt", out / "tb" / "events.out.tfevents.1.h.2"]
    stale = [out / "last.ptq7w_x2ab.tmp", out / ".validation.csv.k3j1.tmp", out / "tb" / "x.tmp"]
    for p in keep + stale:
        p.write_text("x")
    runlog.prepare_run_dir(out, resume=True)
    assert all(p.exists() for p in keep) and not any(p.exists() for p in stale)
    (out / "resume.ptabc.tmp").write_text("x")
    with pytest.raises(FileExistsError, match="not empty"):
        runlog.prepare_run_dir(out, resume=False)          # a new run touches nothing
    assert (out / "resume.ptabc.tmp").exists()


def test_user_errors_are_one_line(capsys):
    import argparse

    p = argparse.ArgumentParser(prog="prog")
    with pytest.raises(SystemExit) as exc:
        runlog.fail(p, KeyError("unknown key 'x'\n  in table y"))
    assert exc.value.code == 2
    assert capsys.readouterr().err.splitlines()[-1] == "prog: error: unknown key 'x' in table y"
