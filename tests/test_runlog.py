"""The training logs: TensorBoard event files read back by TensorBoard, CSV resume."""

from __future__ import annotations

import csv
import math
import os
import re
import socket
import time

import numpy as np
import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboardX import RecordWriter

from crowdnav_mz.runlog import CSVLogger, TensorBoardWriter, truncate_csv_after

# An event file written by the writer this module had before tensorboardX (its own TFRecord and
# protobuf encoding): the file_version event, steps 1-3 with two values in one event each, and
# the first bytes of step 4's record, cut where a killed run stopped writing.
OLD_WRITER_FILE_HEX = (
    "1a00000000000000129bd82d090000000065cdcd4110001a0d627261696e2e4576656e743a32fa9ca4323c00"
    "000000000000c8b7a352090000800065cdcd4110012a2f0a140a0d6368617274732f72657475726e15000080"
    "3e0a170a1076616c2f737563636573735f72617465150000403ff42c70793c00000000000000c8b7a3520900"
    "00000165cdcd4110022a2f0a140a0d6368617274732f72657475726e150000003f0a170a1076616c2f737563"
    "636573735f72617465150000003ff90cdbc03c00000000000000c8b7a352090000800165cdcd4110032a2f0a"
    "140a0d6368617274732f72657475726e150000403f0a170a1076616c2f737563636573735f72617465150000"
    "803ee7e7cb752300000000000000b09f7743090000000265cdcd4110042a160a140a0d6368617274732f7265"
    "7475726e15000080"
)


def _tensorboard(log_dir) -> dict[str, list[tuple[int, float]]]:
    """What TensorBoard shows of ``log_dir``: ``{tag: [(step, value), …]}``, as its event
    accumulator loads the directory (every event file, in name order, purges applied)."""
    accumulator = EventAccumulator(str(log_dir))
    accumulator.Reload()
    return {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)]
            for tag in accumulator.Tags()["scalars"]}


def _same(a: list[tuple[int, float]], b: list[tuple[int, float]]) -> bool:
    return len(a) == len(b) and all(
        s == t and (v == w or (math.isnan(v) and math.isnan(w))) for (s, v), (t, w) in zip(a, b))


def _cut_record(path) -> bytes:
    """The first bytes of a record (written to ``path``): what a run killed in the middle of a
    write leaves."""
    writer = RecordWriter(str(path))
    writer.write(b"\x10\x07" + bytes(40))
    writer.close()
    return path.read_bytes()[:-5]


# --- TensorBoardWriter ----------------------------------------------------------------------


def test_tensorboard_reads_back_each_tag_step_value_and_wall_time(tmp_path):
    with TensorBoardWriter(tmp_path / "tb", filename_suffix=".from0") as writer:
        for step in range(1, 4):
            writer.add_scalars({"charts/return": step / 4, "val/ü": -step}, step, wall_time=step)
        writer.add_scalars({"losses/td": math.nan, "charts/big": 1e39, "charts/tenth": 0.1}, 4)
        writer.add_scalar("charts/return", np.float32(2.5), 5, wall_time=9.0)
    (name,) = os.listdir(tmp_path / "tb")
    host = re.escape(socket.gethostname())
    assert re.fullmatch(rf"events\.out\.tfevents\.\d{{10}}\.{host}\.\d{{19}}\.{os.getpid()}\.from0",
                        name)
    shown = _tensorboard(tmp_path / "tb")
    assert set(shown) == {"charts/return", "val/ü", "losses/td", "charts/big", "charts/tenth"}
    assert shown["charts/return"] == [(1, 0.25), (2, 0.5), (3, 0.75), (5, 2.5)]
    assert shown["val/ü"] == [(1, -1.0), (2, -2.0), (3, -3.0)]
    assert _same(shown["losses/td"], [(4, math.nan)])          # NaN is kept
    assert shown["charts/big"] == [(4, math.inf)]              # float32: beyond its range, inf
    assert shown["charts/tenth"] == [(4, float(np.float32(0.1)))]
    accumulator = EventAccumulator(str(tmp_path / "tb"))
    accumulator.Reload()
    assert [e.wall_time for e in accumulator.Scalars("charts/return")][:3] == [1.0, 2.0, 3.0]
    before = time.time()
    assert before - 60 < accumulator.Scalars("losses/td")[0].wall_time <= before  # now


def test_a_running_job_s_events_reach_the_file_within_flush_secs(tmp_path):
    writer = TensorBoardWriter(tmp_path, flush_secs=0.1)
    try:
        writer.add_scalar("charts/return", 1.0, 1)
        deadline = time.monotonic() + 10
        while not _tensorboard(tmp_path) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _tensorboard(tmp_path) == {"charts/return": [(1, 1.0)]}    # the file is still open
    finally:
        writer.close()


def test_a_closed_writer_refuses_more_and_a_step_must_fit_in_int64(tmp_path):
    writer = TensorBoardWriter(tmp_path)
    writer.close()
    writer.close()                                             # closing again does nothing
    with pytest.raises(ValueError, match="is closed"):
        writer.add_scalar("a", 1.0, 1)
    assert len(os.listdir(tmp_path)) == 1                      # no second file opened
    with TensorBoardWriter(tmp_path / "b") as writer, pytest.raises(ValueError, match="range"):
        writer.add_scalar("a", 1.0, 2**63)


def test_a_resumed_run_shows_each_step_once(tmp_path):
    """Killed after step 6 with its last checkpoint at 4 (and half a record written); resumed
    with ``purge_step=5``, the run logs 5 on again: TensorBoard shows each step once, the
    resumed run's values from 5 on, and none of the killed run's later steps."""
    tb = tmp_path / "tb"
    with TensorBoardWriter(tb, filename_suffix=".from0") as killed:
        for step in range(1, 7):
            killed.add_scalars({"charts/return": step, "losses/td": -step}, step)
        killed.add_scalar("val/success_rate", 0.5, 6)          # not logged again below
    (killed_file,) = tb.iterdir()
    with open(killed_file, "ab") as file:
        file.write(_cut_record(tmp_path / "record"))
    size = killed_file.stat().st_size
    with TensorBoardWriter(tb, filename_suffix=".from4", purge_step=5) as resumed:
        for step in range(5, 9):
            resumed.add_scalars({"charts/return": 10 * step, "losses/td": -10 * step}, step)
    assert sorted(os.listdir(tb))[0] == killed_file.name       # TensorBoard reads it first
    shown = _tensorboard(tb)
    assert shown["charts/return"] == [(1, 1), (2, 2), (3, 3), (4, 4), (5, 50), (6, 60), (7, 70),
                                      (8, 80)]
    assert shown["losses/td"] == [(s, -v) for s, v in shown["charts/return"]]
    assert shown["val/success_rate"] == []
    assert killed_file.stat().st_size == size                  # nothing rewritten


def test_an_old_run_s_file_stays_readable_and_a_resume_purges_it(tmp_path):
    old = tmp_path / "events.out.tfevents.1000000000.host.1.from0"
    old.write_bytes(bytes.fromhex(OLD_WRITER_FILE_HEX))
    assert _tensorboard(tmp_path) == {"charts/return": [(1, 0.25), (2, 0.5), (3, 0.75)],
                                      "val/success_rate": [(1, 0.75), (2, 0.5), (3, 0.25)]}
    with TensorBoardWriter(tmp_path, filename_suffix=".from2", purge_step=3) as resumed:
        resumed.add_scalars({"charts/return": 0.0}, 3)
    assert _tensorboard(tmp_path) == {"charts/return": [(1, 0.25), (2, 0.5), (3, 0.0)],
                                      "val/success_rate": [(1, 0.75), (2, 0.5)]}
    assert old.read_bytes() == bytes.fromhex(OLD_WRITER_FILE_HEX)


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
