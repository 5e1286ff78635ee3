"""Every command block of the README and docs/ works as written, from a fresh shell.

``bash`` blocks run in ``bash --noprofile --norc -e`` with a minimal environment (``PATH``,
``HOME``), in a scratch directory that links the repository's files, so relative paths
work and what a command writes stays out of the checkout. ``python`` blocks run with the
venv's interpreter there. ``text``/``yaml`` blocks are shown, not run. An HTML comment
right before a block changes how it is run:

- ``<!-- docs-test: until-interrupt S -->``: a command that runs until Ctrl-C (a node): it
  must still run after S seconds, then SIGINT must end it with exit code 0;
- ``<!-- docs-test: lines N[,M] (why) -->``: only those lines run (e.g. the README's first
  block, whose second line is this test suite itself);
- ``<!-- docs-test: skip (why) -->``: not run; the reason is part of the docs.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md'))]
BLOCK = re.compile(r'(?:<!-- docs-test: (?P<how>[^>]*?) -->\n)?```(?P<lang>\w*)\n(?P<body>.*?)```',
                   re.S)
#: Top-level entries the scratch directory must not link (outputs of earlier runs).
OUTPUTS = {'figures', 'out', 'build', 'install', 'log', 'ws', '.git', '.pytest_cache',
           '.ruff_cache', '.mypy_cache', '.hypothesis', '.lock'}


def blocks() -> list[tuple[str, str, str, str]]:
    """``(id, lang, how, body)`` of every bash and python block of the docs."""
    out = []
    for doc in DOCS:
        text = doc.read_text(encoding='utf-8')
        for m in BLOCK.finditer(text):
            if m.group('lang') not in ('bash', 'python'):
                continue
            line = text[:m.start('body')].count('\n') + 1
            out.append((f'{doc.relative_to(ROOT)}:{line}', m.group('lang'),
                        (m.group('how') or 'run').strip(), m.group('body')))
    return out


BLOCKS = blocks()


@pytest.fixture
def scratch(tmp_path: Path) -> Path:
    for entry in ROOT.iterdir():
        if entry.name not in OUTPUTS and not entry.name.endswith(('.csv', '.mcap', '.db3')):
            (tmp_path / entry.name).symlink_to(entry)
    return tmp_path


def _env(tmp: Path) -> dict[str, str]:
    return {'PATH': '/usr/local/bin:/usr/bin:/bin', 'HOME': str(tmp),
            'ROS_DOMAIN_ID': str(170 + os.getpid() % 20), 'ROS_LOG_DIR': str(tmp / 'roslog'),
            'HYPOTHESIS_PROFILE': os.environ.get('HYPOTHESIS_PROFILE', 'default')}


def _command(lang: str, body: str) -> list[str]:
    if lang == 'python':
        return [str(ROOT / '.venv' / 'bin' / 'python'), '-c', body]
    return ['bash', '--noprofile', '--norc', '-e', '-c', body]


def test_the_docs_have_runnable_blocks() -> None:
    ids = [b[0] for b in BLOCKS if not b[2].startswith('skip')]
    assert any(i.startswith('README.md') for i in ids)
    assert len(ids) >= 8, ids


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize(('where', 'lang', 'how', 'body'), BLOCKS, ids=[b[0] for b in BLOCKS])
def test_block_runs(where: str, lang: str, how: str, body: str, scratch: Path) -> None:
    if how.startswith('skip'):
        assert re.fullmatch(r'skip \(.+\)', how), f'{where}: a skip must say why'
        return  # not run, and the docs say why
    if how.startswith('lines'):
        wanted = {int(v) for v in how.split()[1].split(',')}
        body = '\n'.join(line for i, line in enumerate(body.splitlines(), 1) if i in wanted)
    cmd = _command(lang, body)
    if how.startswith('until-interrupt'):
        seconds = float(how.split()[1])
        proc = subprocess.Popen(cmd, cwd=scratch, env=_env(scratch), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, start_new_session=True)
        time.sleep(seconds)
        assert proc.poll() is None, f'{where} ended by itself:\n{proc.communicate()[0].decode()}'
        os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=60)[0].decode(errors='replace')
        assert proc.returncode == 0, f'{where}: exit {proc.returncode}\n{out}'
        assert 'Traceback' not in out, out
        return
    proc = subprocess.run(cmd, cwd=scratch, env=_env(scratch), capture_output=True,
                          text=True, timeout=600, check=False)
    assert proc.returncode == 0, (f'{where}: exit {proc.returncode}\n--- stdout\n'
                                  f'{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}')
    assert 'Traceback' not in proc.stderr, proc.stderr


if __name__ == '__main__':  # list the blocks
    for b in BLOCKS:
        print(b[0], b[1], b[2], file=sys.stdout)
