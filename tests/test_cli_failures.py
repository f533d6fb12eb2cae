"""Every failure of the command lines is one stderr line, a documented exit status, and nothing left.

Issue 17, item 5: config values that used to pass validation and then crash, output paths
that used to be checked only after the run, two outputs on one path, Ctrl-C and SIGTERM,
a sweep's fail-fast guard, numerical warnings and unclear messages. Each case runs the
command as a user does (a subprocess in its own empty folder, or ``main([...])``) and checks
the exit status, that stderr is one line naming the flag or config key, and that the folder
holds nothing new afterwards (no results/ folder, no partial or temporary files).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).resolve().parent
if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))
from cli_checks import ENV, cli, one_line, tree, wait_for  # noqa: E402
from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.ui.experiments import main as experiments_main  # noqa: E402


def _writes_fail_in(folder: Path) -> bool:
    """True if creating a file in ``folder`` fails here (so a test of it can run)."""
    probe = folder / ".probe"
    try:
        probe.write_text("")
    except OSError:
        return True
    probe.unlink()
    return False


@pytest.fixture()
def read_only(tmp_path) -> Path:
    """A folder where no file can be created: a chmod'ed one, or /sys where that does not bind
    (root ignores permission bits); skipped where neither refuses a write."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    if _writes_fail_in(folder):
        yield folder
        folder.chmod(0o755)
        return
    folder.chmod(0o755)
    if Path("/sys").is_dir() and _writes_fail_in(Path("/sys")):
        yield Path("/sys")
        return
    pytest.skip("no folder refuses writes here (root without /sys)")


# -- python -m swarmsim.run: bad input, exit 2, one line, nothing created -----------------------
TOML_CASES = [
    ("l_r-0", "[swarm]\nl_r = 0.0\n", "swarm.l_r"),
    ("l_a-0", "[swarm]\nl_a = 0.0\n", "swarm.l_a"),
    ("Q-0-R-0", "[filters]\nQ = 0.0\nR = 0.0\n", "filters.R"),
    ("B-abc", '[filters]\nB = "abc"\n', "filters.B"),
    ("window-0", "[locating]\nwindow = 0\n", "locating.window"),
    ("min_samples-0", "[locating]\nmin_samples = 0\n", "locating.min_samples"),
    ("peak-0", "[sensor]\npeak = 0.0\n", "sensor.peak"),
    ("peak-negative", "[sensor]\npeak = -1\n", "sensor.peak"),
    ("width_factor-tiny", "[sensor]\nwidth_factor = 1e-300\n", "sensor.width_factor"),
    ("heading-north", '[start]\nheading_deg = "north"\n', "start.heading_deg"),
    ("centres-wrong-count", "[start]\ncentres = [[5.0, 5.0], [15.0, 15.0]]\n", "start.centres"),
    ("psnr-huge", "[sensor]\npsnr_db = 1e300\n", "sensor.psnr_db"),
    ("rs-huge", "[sensor]\nrs = 1e300\n", "sensor.rs"),
]

FLAG_CASES = [
    ("psnr-1e300", ["--psnr", "1e300"], "--psnr"),
    ("psnr-minus-7000", ["--psnr", "-7000"], "--psnr"),
    ("arena-1e300", ["--arena", "1e300"], "--arena"),
    ("rs-1e300", ["--rs", "1e300"], "--rs"),
    ("mu-just-above-1", ["--mu", "1.0000001"], "--mu"),
    ("config-directory", ["--config", "."], "--config"),
    ("vehicle-not-xml", ["--vehicle", "notxml.xml"], "--vehicle"),
    ("vehicle-directory", ["--vehicle", "cars.xml"], "--vehicle"),
    ("vehicle-directory-no-suffix", ["--vehicle", "cars"], "--vehicle"),
    ("summary-under-a-file", ["--summary", "notxml.xml/s.json"], "--summary"),
    ("rrd-under-a-file", ["--rrd", "notxml.xml/run.rrd"], "--rrd"),
    ("summary-is-rrd", ["--summary", "same.out", "--rrd", "same.out"], "--rrd"),
    ("summary-is-default-rrd", ["--summary", "results/run_seed0.rrd"], "--rrd"),
]

INPUTS = {"notxml.xml": "this is not XML\n"}


def _case_dir(root: Path, name: str) -> Path:
    folder = root / name
    folder.mkdir()
    for file, text in INPUTS.items():
        (folder / file).write_text(text)
    (folder / "cars.xml").mkdir()
    (folder / "cars").mkdir()
    return folder


@pytest.fixture(scope="module")
def run_errors(tmp_path_factory) -> dict:
    """Every run case (TOML, flag, and each TOML case again through --replay), concurrently."""
    import mujoco

    from swarmsim import __version__

    root = tmp_path_factory.mktemp("run_errors")
    jobs = []
    for name, text, key in TOML_CASES:
        folder = _case_dir(root, f"toml-{name}")
        (folder / "c.toml").write_text(text)
        jobs.append((f"toml-{name}", folder, ["--config", "c.toml"]))
        folder = _case_dir(root, f"replay-{name}")
        config = SimConfig().to_dict()
        for section, values in tomllib.loads(text).items():
            config[section].update(values)
        (folder / "summary.json").write_text(json.dumps(
            {"version": __version__, "mujoco_version": mujoco.__version__, "config": config, "seed": 0}))
        jobs.append((f"replay-{name}", folder, ["--replay", "summary.json"]))
    for name, args, _ in FLAG_CASES:
        jobs.append((f"flag-{name}", _case_dir(root, f"flag-{name}"), args))

    def one(job):
        name, folder, args = job
        before = tree(folder)
        extra = [] if "--replay" in args else ["--duration", "1"]
        proc = cli("swarmsim.run", [*args, *extra, "--quiet"], cwd=folder)
        return name, (proc, before, tree(folder))

    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(pool.map(one, jobs))


@pytest.mark.parametrize("name, text, key", TOML_CASES, ids=[c[0] for c in TOML_CASES])
def test_config_values_that_used_to_crash_are_refused(run_errors, name, text, key):
    for how, flag in (("toml", "--config"), ("replay", "--replay")):
        proc, before, after = run_errors[f"{how}-{name}"]
        assert proc.returncode == 2, (how, proc.stderr)
        line = one_line(proc, flag, f"{key} must be ")
        assert after == before and proc.stdout == ""
        if name == "centres-wrong-count":
            assert "n_swarms = 4" in line  # an error, not silently dropped


@pytest.mark.parametrize("name, args, flag", FLAG_CASES, ids=[c[0] for c in FLAG_CASES])
def test_bad_flags_and_output_paths_are_refused_before_the_run(run_errors, name, args, flag):
    proc, before, after = run_errors[f"flag-{name}"]
    assert proc.returncode == 2, proc.stderr
    line = one_line(proc, flag, "allowed")
    assert after == before and proc.stdout == ""  # no results/ folder, no partial file
    if name == "vehicle-not-xml":
        assert "XML_ERROR_PARSING_TEXT" in line  # MuJoCo's whole message, not "XML parse error 8:"
    if name.startswith("vehicle-directory"):
        assert "is a directory" in line and "does not exist" not in line


@pytest.mark.parametrize("flag, name", [("--summary", "s.json"), ("--rrd", "run.rrd")])
def test_an_output_in_a_read_only_folder_is_refused_before_the_run(tmp_path, read_only, flag, name):
    work = tmp_path / "work"
    work.mkdir()
    started = time.monotonic()
    proc = cli("swarmsim.run", [flag, str(read_only / name), "--duration", "50", "--quiet"], cwd=work)
    assert proc.returncode == 2, proc.stderr
    one_line(proc, flag, "cannot", "allowed")
    assert tree(work) == [] and not (read_only / name).exists()
    assert time.monotonic() - started < 60  # refused up front, not after a 50-time-unit run


def test_experiments_out_in_a_read_only_folder_is_refused(tmp_path, read_only, capsys):
    for out in (read_only / "res", tmp_path / "file" / "res"):
        (tmp_path / "file").write_text("x")
        code = experiments_main(["tables", "--out", str(out), "--trials", "1", "--rows", "4", "--cases", "1",
                                 "--workers", "0", "--trial-fn", "sweep_fakes:fake_trial"])
        assert code == 2
        one_line(capsys.readouterr().err, "--out", "allowed")
        assert not out.exists()


def test_scaling_cli_refuses_a_huge_radius(tmp_path):
    proc = cli("swarmsim.scaling", ["--rs", "1e300"], cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == ""
    one_line(proc, "--rs", "allowed")
    assert tree(tmp_path) == []


def test_sweep_config_values_that_used_to_crash_are_refused(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    for text, key in (("[swarm]\nl_r = 0.0\n", "swarm.l_r"), ('[filters]\nB = "abc"\n', "filters.B")):
        cfg.write_text(text)
        for command in (["tables", "--rows", "4", "--cases", "1"], ["scaling", "--points", "2"]):
            out = tmp_path / "res"
            code = experiments_main([*command, "--out", str(out), "--config", str(cfg), "--trials", "1",
                                     "--workers", "0"])
            assert code == 2
            one_line(capsys.readouterr().err, "--config", key)
            assert not out.exists()


# -- Ctrl-C and SIGTERM --------------------------------------------------------------------------
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["ctrl-c", "sigterm"])
@pytest.mark.parametrize("rrd", [None, "out/run.rrd"], ids=["default-rrd", "rrd-in-new-folder"])
def test_run_interrupted_leaves_nothing(tmp_path, sig, status, rrd):
    """Signal once the recording's partial file exists (the run is under way)."""
    args = ["--duration", "100000", "--targets", "0", "--quiet", *(["--rrd", rrd] if rrd else [])]
    proc = subprocess.Popen([sys.executable, "-m", "swarmsim.run", *args], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: any(".partial" in p for p in tree(tmp_path)))
        time.sleep(0.3)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == status, err
    one_line(err, "python -m swarmsim.run", "interrupted (Ctrl-C)" if status == 130 else "terminated (SIGTERM)")
    assert tree(tmp_path) == []  # no partial recording, no results/ or out/ folder


@pytest.mark.parametrize("delay, group", [(0.5, False), (0.9, False), (1.3, False), (1.0, True), (1.5, True)],
                         ids=["0.5s", "0.9s", "1.3s", "0.9s-group", "1.5s-group"])
def test_sweep_interrupted_in_its_first_second_is_one_line(tmp_path, delay, group):
    """Ctrl-C while the sweep starts (imports, checks, the forkserver and workers starting).

    ``group``: to the whole process group, as a terminal sends it; the forkserver, importing
    its preload modules then, printed a KeyboardInterrupt traceback of its own (QA pass 2)."""
    args = ["tables", "--out", "res", "--trials", "2", "--rows", "4", "--cases", "1", "--workers", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "swarmsim.experiments", *args], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=group)
    try:
        time.sleep(delay)
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the signal")  # a very fast machine
    assert proc.returncode == 130, err
    line = one_line(err, "interrupted (Ctrl-C)")
    assert "ImportError" not in line and "--trial-fn" not in line
    trials = tmp_path / "res" / "trials.csv"
    if trials.exists():  # a trial was recorded: the log is kept, to resume
        assert "rerun the same command" in line and len(list(csv.DictReader(trials.open()))) >= 1
    else:
        assert tree(tmp_path) == []


def test_sweep_sigterm_exits_143_with_one_line(tmp_path):
    args = ["tables", "--out", "res", "--trial-fn", "sweep_fakes:slow_trial", "--trials", "10", "--rows", "4",
            "--cases", "1", "--workers", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "swarmsim.experiments", *args], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    trials = tmp_path / "res" / "trials.csv"
    try:
        wait_for(lambda: trials.exists() and trials.read_text().count("\n") >= 2)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    one_line(err, "terminated (SIGTERM)", "rerun the same command")
    assert sorted(p.name for p in (tmp_path / "res").iterdir()) == ["trials.csv"]


# -- the fail-fast guard and failed trials ------------------------------------------------------
def _tables(out: Path, *extra: str) -> int:
    return experiments_main(["tables", "--out", str(out), "--rows", "4*,4", "--cases", "1", "--workers", "0",
                             *extra])


def test_with_fail_fast_0_a_mostly_failing_sweep_runs_to_the_end(tmp_path, capsys):
    out = tmp_path / "res"
    code = _tables(out, "--trials", "8", "--trial-fn", "sweep_fakes:mostly_failing_trial", "--fail-fast", "0",
                   "--quiet")
    assert code == 3
    lines = capsys.readouterr().err.splitlines()
    rows = list(csv.DictReader((out / "trials.csv").open()))
    finals = {(r["digest"], r["seed"]): r["status"] for r in rows}
    failed = sum(1 for s in finals.values() if s == "failed")
    assert len(finals) == 16 and 0 < failed < 16
    assert len(lines) == 1 and f"finished with {failed} of 16 trials failed" in lines[-1] and "exit status 3" in lines[-1]
    assert (out / "summary.csv").exists() and (out / "tables.md").exists()


def test_the_default_guard_stops_a_sweep_whose_first_attempts_all_fail(tmp_path, capsys):
    out = tmp_path / "res"
    assert _tables(out, "--trials", "8", "--trial-fn", "sweep_fakes:bad_result_trial", "--fail-fast", "3") == 1
    line = one_line(capsys.readouterr().err, "--fail-fast 3", "the first 3 trial attempts all failed",
                     "--retry-failed")
    assert "--fail-fast 0" in line
    assert len(list(csv.DictReader((out / "trials.csv").open()))) == 3


def test_fail_fast_must_be_a_count(tmp_path, capsys):
    assert _tables(tmp_path / "res", "--fail-fast", "-1", "--trial-fn", "sweep_fakes:fake_trial") == 2
    one_line(capsys.readouterr().err, "--fail-fast", "allowed")
    assert not (tmp_path / "res").exists()


def test_no_committed_file_names_a_path_of_this_machine():
    import re

    repo = TESTS_DIR.parent
    files = subprocess.run(["git", "ls-files"], cwd=repo, capture_output=True, text=True)
    if files.returncode != 0:
        pytest.skip("not a git checkout")
    pattern = re.compile(r"(?<![\w.:/])/(?:work|root|home|Users)/\w")
    offenders = []
    for name in files.stdout.splitlines():
        path = repo / name
        if path.suffix in (".png", ".rrd", ".xml", ".csv") or not path.is_file() or path.name == Path(__file__).name:
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        offenders += [name for line in text.splitlines() if pattern.search(line)]
    assert offenders == []


def test_an_interruption_swallowed_in_a_callback_is_raised_again():
    """ctypes (numba's compiler calls back into Python) swallows exceptions raised in callbacks;
    an interruption that is not acknowledged is sent again, so the program still stops."""
    from swarmsim.ui import signals

    with signals.handled():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
        except KeyboardInterrupt:
            pass  # swallowed, as in a C callback
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            time.sleep(10)
        assert time.monotonic() - started < 5
        assert signals.exit_status(KeyboardInterrupt()) == 130  # acknowledges: no third signal
        time.sleep(signals.REDELIVER_AFTER + 0.5)
