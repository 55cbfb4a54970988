"""`gantrycal serve` on a taken port says so, with the fix, before anything starts."""

from __future__ import annotations

import socket

from cli.main import main


def test_taken_port_is_named_with_the_fix(tmp_path, capsys):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc = main(["serve", "--port", str(port), "--data-dir", str(tmp_path), "--no-viewer"])
    out = capsys.readouterr()
    assert rc == 2
    assert f"port {port}" in out.err and "already in use" in out.err
    assert f"make run PORT={port + 1}" in out.err
    assert "serving on" not in out.out
