"""Which kernel decide() runs its hot loops on, and what is said about it: these run
whether or not protocol._fast was built (tests/unit/test_fast.py needs it built)."""

from __future__ import annotations

import os
import shutil
import sysconfig

import pytest

import protocol.decision as dec


def test_the_compiled_kernel_is_built_and_in_use_where_a_compiler_is():
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        pytest.skip(f"no C compiler ({cc}) on this machine")
    assert dec._fast is not None, "a C compiler is here but protocol._fast was not built"
    assert dec.kernel_built()
    if os.environ.get("ZFLEET_KERNEL", "c") == "c":
        assert dec.kernel() == "c"


def test_the_cli_says_when_the_compiled_kernel_is_missing(monkeypatch, capsys):
    from world.cli import main

    assert main(["validate", "paper-20"]) == 0
    assert ("protocol._fast" in capsys.readouterr().err) is not dec.kernel_built()
    monkeypatch.setitem(dec._KERNEL, "c", None)
    assert not dec.kernel_built()
    assert main(["validate", "paper-20"]) == 0
    err = capsys.readouterr().err
    assert "note: protocol._fast was not built at install (no C compiler then)" in err
    assert "5x slower" in err
