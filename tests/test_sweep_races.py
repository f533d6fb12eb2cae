"""Two sweeps into one folder at once: one writes, the other is refused, and nothing is lost.

Found by a QA pass: two identical ``tables`` sweeps started at the same instant both found no
trials.csv; the one that lost the log's lock then removed, as "a log this stopped sweep
created and recorded nothing in", the log the other had just created and was writing. The
winner's trials went to an unlinked file and it ended with status 0 and an empty summary.
"""

from __future__ import annotations

import os

import pytest

from swarmsim.sweeps import SweepError
from swarmsim.sweeps.runner import nothing_left_if_stopped
from swarmsim.sweeps.triallog import _TrialLog, read_trials

COLUMNS = ["digest", "seed", "status"]


def test_the_sweep_that_loses_the_lock_leaves_the_winners_log(tmp_path):
    log = tmp_path / "res" / "trials.csv"
    with pytest.raises(SweepError, match="another sweep is writing"):
        with nothing_left_if_stopped(log, COLUMNS):  # the loser found no log, as the winner did
            winner = _TrialLog(log, COLUMNS)          # ... which now creates it and holds its lock
            _TrialLog(log, COLUMNS)                   # the loser's own open: refused
    try:
        assert log.exists()
        winner.append({"digest": "d", "seed": 1, "status": "ok"})
        assert [r["seed"] for r in read_trials(log, COLUMNS)] == ["1"]  # written to the file at that path
    finally:
        winner.close()


def test_an_empty_log_nobody_holds_is_still_removed(tmp_path):
    log = tmp_path / "res" / "trials.csv"
    with pytest.raises(KeyboardInterrupt):
        with nothing_left_if_stopped(log, COLUMNS):
            _TrialLog(log, COLUMNS).close()
            raise KeyboardInterrupt
    assert not log.exists() and not log.parent.exists()


def test_a_log_removed_between_open_and_lock_is_opened_again(tmp_path, monkeypatch):
    """The other half of the race: the file locked must be the file at the path."""
    import fcntl

    log = tmp_path / "trials.csv"
    log.write_text("")
    real, calls = fcntl.flock, []

    def flock_after_removal(fd, op):
        if not calls:
            os.unlink(log)  # the losing sweep removes the empty log just before this lock
        calls.append(fd)
        return real(fd, op)

    monkeypatch.setattr(fcntl, "flock", flock_after_removal)
    trial_log = _TrialLog(log, COLUMNS)
    try:
        assert len(calls) == 2 and os.path.samestat(os.fstat(trial_log._fd), os.stat(log))
        trial_log.append({"digest": "d", "seed": 2, "status": "ok"})
        assert [r["seed"] for r in read_trials(log, COLUMNS)] == ["2"]
    finally:
        trial_log.close()


def test_two_checks_of_one_new_output_folder_at_once_both_pass(tmp_path, monkeypatch):
    """The loser of the race above once exited 2, "--out: cannot write in ... (File exists)":
    both commands' checks made the new folder, and the second mkdir failed."""
    from pathlib import Path

    from swarmsim.sweeps.files import folder_problem

    out = tmp_path / "new" / "res"
    real_mkdir = Path.mkdir

    def mkdir_after_the_other(self, *args, **kwargs):
        real_mkdir(self, *args, **kwargs)  # the other command made it first ...
        raise FileExistsError(17, "File exists", str(self))  # ... so this one's mkdir fails

    monkeypatch.setattr(Path, "mkdir", mkdir_after_the_other)
    assert folder_problem(out) is None
