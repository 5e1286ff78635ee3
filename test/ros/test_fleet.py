"""``sioc fleet`` on a LocalCluster of 2 workers: 200 recordings, 10 % corrupt, 3 odd bags.

The fleet (:func:`sioc_ros.fleet.synthetic.make_fleet`): noisy sim-1 runs (the ``noisy``
estimator gives each estimate a covariance), a quarter of the good ones bags, the rest
CSVs; 20 corrupt files of 7 kinds; 3 bags of a robot with ``q1 = 1.2`` instead of 1
(sim 1's std of ``q1`` is about 3e-3 here, so they are ~60 std away). The cluster binds
127.0.0.1 with the dashboard off; run it in the private network namespace
(``in_netns``, docs/install.md).
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from contextlib import redirect_stdout

import numpy as np
import pytest

from sioc_core.constraints import Normalization
from sioc_core.paper import config_path
from sioc_ros.cli import main as cli
from sioc_ros.fleet.inputs import find_recordings
from sioc_ros.fleet.run import FleetError, FleetOptions, run_fleet, summary
from sioc_ros.fleet.synthetic import Q_ODD, make_fleet
from sioc_ros.fleet.table import Journal, read_table
from sioc_ros.fleet.task import RecordingTimeout, deadline, run_recording
from sioc_ros.pipeline.pool import pool

pytest.importorskip('distributed')
pytestmark = pytest.mark.slow

STEPS = 30


@pytest.fixture(scope='module')
def fleet(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp('fleet')
    return make_fleet(root / 'recordings', count=200, corrupt=20, odd=3, steps=STEPS)


@pytest.fixture(scope='module')
def job(fleet, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp('results') / 'results.parquet'
    stream = io.StringIO()
    opts = FleetOptions(str(fleet.config), [str(fleet.config.parent)], str(out), workers=2,
                        dashboard=None, timeout=120.0, progress=False,
                        plot=str(out.parent / 'fleet.png'))
    result = run_fleet(opts, stream)
    return result, out, stream.getvalue()


def _by_path(rows):
    return {row['path']: row for row in rows}


def test_the_job_ran_every_recording_on_two_loopback_workers(fleet, job):
    result, out, log = job
    assert 'local cluster of 2 worker processes at tcp://127.0.0.1:' in log
    assert 'dashboard off' in log
    assert result.ran == 200 and result.reused == 0
    assert [row['path'] for row in result.rows] == [str(p) for p in fleet.all]
    assert len({row['worker'] for row in result.rows}) == 2  # both workers took some
    table = read_table(out)
    assert [r['path'] for r in table] == [r['path'] for r in result.rows]
    assert not Journal(out).path.exists()  # folded into the table at the end
    assert (out.parent / 'fleet.png').stat().st_size > 10_000


def test_every_good_row_equals_sioc_estimate(fleet, job):
    """The row is the last identification of estimate_records (what sioc estimate runs)."""
    rows = _by_path(job[0].rows)
    config = str(fleet.config)
    for path in fleet.good + fleet.odd:
        row = rows[str(path)]
        assert row['error'] is None, row['error']
        counts: dict[str, int] = {}
        _, records = cli.estimate_records(config, str(path), counts=counts)
        last = [r for r in records if r.identified][-1]
        assert row['weights'] == last.weights.tolist()
        assert row['std'] == last.std.tolist()
        assert row['covariance'] == last.covariance.ravel().tolist()
        assert (row['certified'], row['reason'], row['final_step']) == (
            last.certified, last.reason, last.step)
        assert row['pairs'] == len(records) == STEPS
        assert row['identifications'] == sum(r.identified for r in records) > 0
        assert row['skipped'] == sum(r.action == 'skip' for r in records)
        assert row['bad_input'] == counts['bad_input'] == 0
        assert row['kind'] == ('bag' if path.suffix == '.mcap' else 'csv')
        assert row['method'] == 'noisy' and row['wall_s'] > 0.0


def test_rows_equal_the_printed_jsonl_of_sioc_estimate(fleet, job):
    """The CLI itself (parsed arguments, printed JSON) on a CSV, a bag and an odd bag."""
    rows = _by_path(job[0].rows)
    bags = [p for p in fleet.good if p.suffix == '.mcap']
    csvs = [p for p in fleet.good if p.suffix == '.csv']
    for path in (csvs[0], bags[0], fleet.odd[0]):
        buf = io.StringIO()
        with redirect_stdout(buf):
            assert cli.main(['estimate', str(fleet.config), '--data', str(path)]) == 0
        records = [json.loads(line) for line in buf.getvalue().splitlines()]
        last = [r for r in records if r['identified']][-1]
        row = rows[str(path)]
        assert row['weights'] == last['weights'] and row['std'] == last['std']
        assert row['covariance'] == [v for line in last['covariance'] for v in line]


def test_corrupt_recordings_are_error_rows(fleet, job):
    rows = _by_path(job[0].rows)
    assert job[0].failed == len(fleet.corrupt) == 20
    for path in fleet.corrupt:
        row = rows[str(path)]
        assert row['error'] and str(path) in row['error'], row
        assert row['weights'] is None and row['pooled'] is False
    kinds = {p.name.split('-', 1)[1]: rows[str(p)]['error'] for p in fleet.corrupt}
    assert 'truncated MCAP' in kinds['truncated.mcap']  # open_reader's check of the footer
    assert 'header must be' in kinds['columns.csv']
    assert 'Float64MultiArray' in kinds['array.mcap']


def test_the_pooled_test_flags_the_odd_robots_and_only_them(fleet, job):
    result = job[0]
    p = result.pooled
    assert p is not None and result.pool_error is None
    rows = _by_path(result.rows)
    flagged = {path for path, row in rows.items() if row['differs']}
    assert flagged == {str(path) for path in fleet.odd}
    assert not p.homogeneous and p.p_value < 1e-10  # one cost for all is rejected
    assert int(p.used.sum()) == len(fleet.good)  # pooled over the 177 that agree
    # the pooled estimate is sim 1's truth within 4 of its (tiny) std
    truth = np.array([1.0, 4.0, 2.0, 3.0, 1.0])
    free = p.std > 0
    assert np.all(np.abs(p.weights - truth)[free] < 4 * p.std[free]), (p.weights, p.std)
    assert p.weights[4] == 1.0 and p.std[4] == 0.0  # the known element
    for path in fleet.odd:
        assert rows[str(path)]['mahalanobis'] > 5 * p.threshold
        row = rows[str(path)]
        assert abs(row['weights'][0] - Q_ODD[0]) < 5 * row['std'][0]
    text = summary(result, 'results.parquet')
    listed = [line for line in text.splitlines() if line.startswith('  ') and '/' in line]
    assert sorted(line.split()[-1] for line in listed) == sorted(str(p) for p in fleet.odd)
    assert 'REJECTED at level 0.01' in text


def test_the_pool_of_the_good_ones_alone_is_homogeneous(fleet, job):
    """Without the odd robots the chi-squared test does not reject (covariances are right)."""
    rows = _by_path(job[0].rows)
    good = [rows[str(p)] for p in fleet.good]
    p = pool([np.array(r['weights']) for r in good],
             [np.array(r['covariance']).reshape(5, 5) for r in good],
             Normalization(index=4, value=1.0))
    assert p.homogeneous, (p.statistic, p.dof, p.p_value)
    assert not p.differs.any() and p.used.all()


def test_a_killed_job_is_finished_by_a_rerun(fleet, tmp_path):
    """SIGKILL the whole job after some rows; the rerun runs only the rest."""
    out = tmp_path / 'killed.csv'
    pattern = str(fleet.config.parent / 'rec00[0-5]*')
    subset = find_recordings([pattern])[0]
    assert len(subset) == 60
    cmd = [sys.executable, '-m', 'sioc_ros.cli', 'fleet', str(fleet.config), pattern,
           '--out', str(out), '--format', 'csv', '--workers', '2', '--dashboard', 'none',
           '--no-progress']
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    journal = Journal(out)
    try:
        end = time.monotonic() + 120
        while len(journal.rows()) < 15 and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the job, its scheduler and its workers
        proc.wait(10)
    before = journal.rows()
    assert 15 <= len(before) < 60, proc.stderr.read().decode() if proc.stderr else ''
    assert not out.exists()  # killed before the end: only the journal holds rows
    stream = io.StringIO()
    opts = FleetOptions(str(fleet.config), [pattern], str(out), fmt='csv', workers=2,
                        dashboard=None, progress=False)
    result = run_fleet(opts, stream)
    assert result.ran == 60 - len({r['path'] for r in before})
    assert result.reused == 60 - result.ran
    table = read_table(out, 'csv')
    assert [r['path'] for r in table] == [r.path for r in subset]
    done_before = {r['path']: r for r in before}
    for row in table:  # the reused rows are the killed job's, the others computed now
        if row['path'] in done_before:
            assert row['finished'] == done_before[row['path']]['finished']
            assert row['weights'] == done_before[row['path']]['weights']
    # a third run has nothing left to do
    again = run_fleet(opts, io.StringIO())
    assert again.ran == 0 and again.reused == 60
    assert [r['weights'] for r in read_table(out, 'csv')] == [r['weights'] for r in table]


def test_a_changed_recording_is_run_again(fleet, tmp_path):
    """The key is path, size and mtime: touching a file makes the rerun redo it."""
    rec = fleet.good[0]
    copy = tmp_path / rec.name
    copy.write_bytes(rec.read_bytes())
    out = tmp_path / 'one.parquet'
    opts = FleetOptions(str(fleet.config), [str(copy)], str(out), workers=1,
                        dashboard=None, progress=False)
    assert run_fleet(opts, io.StringIO()).ran == 1
    assert run_fleet(opts, io.StringIO()).ran == 0
    os.utime(copy, ns=(time.time_ns(), time.time_ns() + 10**9))
    assert run_fleet(opts, io.StringIO()).ran == 1


def test_the_timeout_makes_an_error_row(fleet):
    """run_recording over its time limit: an error row, in the worker's own thread."""
    rec = find_recordings([str(fleet.good[0])])[0][0]
    row = run_recording(rec, str(fleet.config), timeout=1e-4)
    assert row['error'] and 'timeout' in row['error'] and row['weights'] is None
    with pytest.raises(RecordingTimeout), deadline(0.05):
        time.sleep(0.01)
        while True:
            pass
    with deadline(5.0):  # ends before its limit: nothing left pending
        pass
    time.sleep(0.01)


def test_the_cli_exit_code_says_some_failed(fleet, tmp_path, capsys):
    out = tmp_path / 'cli.parquet'
    paths = [str(fleet.good[0]), str(fleet.corrupt[0]), str(tmp_path / 'missing.csv')]
    code = cli.main(['fleet', str(fleet.config), *paths, '--out', str(out), '--workers',
                     '1', '--dashboard', 'none', '--plot', str(tmp_path / 'fleet.png')])
    assert code == 3
    text = capsys.readouterr().out
    assert '3 recordings: 1 estimated, 2 failed' in text
    assert 'no pooled estimate: cannot pool: 1 of 1' in text
    rows = _by_path(read_table(out))
    assert rows[paths[2]]['error'].endswith('missing.csv: no such file or directory')
    assert rows[paths[2]]['kind'] == 'missing' and rows[paths[1]]['error']
    assert cli.main(['fleet', str(fleet.config), str(tmp_path / 'none*.csv'), '--out',
                     str(out), '--workers', '1']) == 2  # nothing to run


def test_an_existing_cluster_by_its_address(fleet, job):
    """--scheduler: the same rows from a cluster the job did not start (loopback here)."""
    from distributed import LocalCluster

    paths = [fleet.good[0], fleet.good[1], fleet.odd[0], fleet.corrupt[0]]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host='127.0.0.1',
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith('tcp://127.0.0.1:')
        stream = io.StringIO()
        opts = FleetOptions(str(fleet.config), [str(p) for p in paths],
                            str(fleet.config.parent.parent / 'remote.parquet'),
                            scheduler=cluster.scheduler_address, progress=False)
        result = run_fleet(opts, stream)
    assert f'scheduler {cluster.scheduler_address}, 1 workers' in stream.getvalue()
    rows, reference = _by_path(result.rows), _by_path(job[0].rows)
    for path in paths:
        for column in ('weights', 'std', 'covariance', 'error', 'pairs'):
            assert rows[str(path)][column] == reference[str(path)][column]


def test_results_inside_an_input_directory_and_unreadable_ones(fleet, tmp_path):
    runs = tmp_path / 'runs'
    runs.mkdir()
    for path in fleet.good[:2]:
        (runs / path.name).write_bytes(path.read_bytes())
    out = runs / 'results' / 'table.csv'  # its directory is made; a rerun does not read it
    opts = FleetOptions(str(fleet.config), [str(runs)], str(out), fmt='csv', workers=1,
                        dashboard=None, progress=False)
    assert len(run_fleet(opts, io.StringIO()).rows) == 2
    again = run_fleet(opts, io.StringIO())
    assert (len(again.rows), again.ran) == (2, 0)
    bad = FleetOptions(str(fleet.config), [str(runs)], str(out), fmt='parquet', workers=1,
                       dashboard=None, progress=False)
    with pytest.raises(FleetError, match='cannot read the earlier results'):
        run_fleet(bad, io.StringIO())  # a CSV read as Parquet: stop before any work


def test_without_covariances_it_says_why_it_cannot_pool(tmp_path):
    """Noise-free data and the exact method (rows): estimates, but no covariance to pool."""
    paths = []
    for i, x0 in enumerate(('1,1,1', '2,-1,0.5')):
        paths.append(tmp_path / f'clean{i}.csv')
        assert cli.main(['simulate', str(config_path('sim1')), '--out', str(paths[-1]),
                         f'--x0={x0}']) == 0
    opts = FleetOptions(str(config_path('sim1')), [str(p) for p in paths],
                        str(tmp_path / 'clean.parquet'), workers=1, dashboard=None,
                        progress=False)
    result = run_fleet(opts, io.StringIO())
    assert result.failed == 0 and result.pooled is None
    assert all(row['method'] == 'rows' and row['covariance'] is None for row in result.rows)
    assert np.allclose(result.rows[0]['weights'], [1, 4, 2, 3, 1], rtol=1e-6)
    assert 'cannot pool: 0 of 2 recordings have an estimate with a covariance (no ' \
           'covariance (the method gives none)); the noisy estimator gives one' in (
               result.pool_error or '')
    assert 'no pooled estimate: cannot pool' in summary(result, 'clean.parquet')


def test_bad_rows_are_counted_and_their_warning_kept(fleet, tmp_path):
    """A CSV with a NaN row: the row is skipped and counted, as sioc estimate does."""
    source = next(p for p in fleet.good if p.suffix == '.csv')
    lines = source.read_text().splitlines()
    fields = lines[5].split(',')
    fields[2] = 'nan'
    lines[5] = ','.join(fields)
    path = tmp_path / 'one_nan.csv'
    path.write_text('\n'.join(lines) + '\n')
    row = run_recording(find_recordings([str(path)])[0][0], str(fleet.config))
    assert row['error'] is None
    assert (row['bad_input'], row['pairs']) == (1, STEPS - 1)
    assert 'non_finite 1 (line 6)' in row['warning']
    _, records = cli.estimate_records(str(fleet.config), str(path))
    assert row['weights'] == [r for r in records if r.identified][-1].weights.tolist()


def test_a_user_model_needs_allow_code(tmp_path, capsys):
    """``system.model`` runs code: refused at start without ``--allow-code``, as in
    ``sioc estimate``; with it every recording is estimated on the workers."""
    cfg = tmp_path / 'pend.yaml'
    cfg.write_text('/**:\n  ros__parameters:\n'
                   '    system: {model: "sioc_core.examples:pendulum", params: {dt: 0.05}}\n'
                   '    normalization: {index: 2}\n'
                   '    demo: {q_true: [2.0, 0.5, 1.0], x0: [1.5, 0.0], steps: 30}\n')
    data = tmp_path / 'p.csv'
    assert cli.main(['simulate', str(cfg), '--out', str(data), '--allow-code']) == 0
    out = tmp_path / 'user.csv'
    args = ['fleet', str(cfg), str(data), '--out', str(out), '--format', 'csv',
            '--workers', '1', '--dashboard', 'none', '--no-progress']
    assert cli.main(args) == 2
    assert '--allow-code' in capsys.readouterr().err and not out.exists()
    assert cli.main([*args, '--allow-code']) == 0
    (row,) = read_table(out, 'csv')
    assert row['error'] is None and row['weights'][0] == pytest.approx(2.0, rel=1e-6)
