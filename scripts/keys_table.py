"""Rewrite the problem-file key table (docs/problem-file.md) from sioc_ros.pipeline.params.KEYS."""

from __future__ import annotations

import sys
from pathlib import Path

from sioc_core.schema import keys_table
from sioc_ros.pipeline.params import KEYS

BEGIN, END = '<!-- keys:begin -->\n', '<!-- keys:end -->\n'


def main() -> int:
    """Replace the block between the markers; 1 if the markers are missing."""
    readme = Path(__file__).resolve().parents[1] / 'docs' / 'problem-file.md'
    text = readme.read_text(encoding='utf-8')
    if BEGIN not in text or END not in text:
        print('docs/problem-file.md has no keys:begin/keys:end markers', file=sys.stderr)
        return 1
    head, rest = text.split(BEGIN, 1)
    _old, tail = rest.split(END, 1)
    readme.write_text(head + BEGIN + keys_table(KEYS) + END + tail, encoding='utf-8')
    return 0


if __name__ == '__main__':
    sys.exit(main())
