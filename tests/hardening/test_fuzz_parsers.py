"""The parser fuzzers (tests/hardening/fuzz_parsers.py) as tests: only documented errors,
bounded memory. ``GANTRYCAL_FUZZ_EXAMPLES`` sets the cases per fuzzer (CI: 2 000 in all)."""

from __future__ import annotations

import pytest

from .fuzz_parsers import FUZZERS


@pytest.mark.parametrize("name", sorted(FUZZERS))
def test_parser_fuzz(name):
    FUZZERS[name]()
