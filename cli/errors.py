"""The one error handler of ``gantrycal``: an exception → the printed refusal and the exit code.

Exit codes (for scripts):

- 0 done (solved and, where the session has verification, PASS);
- 1 a negative answer: ``registry show|activate`` of an unknown calibration, ``db status`` of a
  schema that is not current, ``inspect`` of a file that cannot be read;
- 2 refused: unusable or inconsistent input (also a gross mistake whose fix ``--apply-fix`` was
  not given for), a bad flag, an unreachable store, a schema mismatch;
- 3 solved but the verification FAILed.

Known errors: :class:`~calib_core.errors.CalibError` (``error:`` / ``hint:`` lines, the bundle's
problems and the offered fix), :class:`OSError`, :class:`CommandError` (a refusal of the command
line itself, ``PROG: message``), and the store's ``StoreUnavailable`` / ``SchemaError``. With
``--json`` a refusal is one ``{"error": {"code", "message", "params", "hint", "problems", ...}}``
object on stdout: the API's error body (backend/errors.py) under "error". Anything else is a
bug and propagates with its traceback.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from calib_core.errors import CalibError
from calib_core.jsonable import jsonable

EXIT_OK = 0
EXIT_NEGATIVE = 1
EXIT_REFUSED = 2
EXIT_VERIFICATION_FAILED = 3


class CommandError(Exception):
    """A refusal by the command line itself (bad flag combination, port taken, ...).

    Printed as ``PROG: message`` on stderr (``message`` may carry indented hint lines), or
    with ``--json`` as the error body with ``code``; the exit code is ``exit_code``.
    """

    def __init__(self, message: str, *, code: str = "command_refused", hint: str = "",
                 exit_code: int = EXIT_REFUSED) -> None:
        super().__init__(message)
        self.message, self.code, self.hint, self.exit_code = message, code, hint, exit_code


def error_body(e: CalibError) -> dict[str, Any]:
    """The API's error body of a core error (always with params, hint and problems)."""
    d = {"code": e.code, "message": e.message, "params": {}, "hint": e.hint, "problems": [],
         **e.fields}
    d["params"] = d.get("params") or {}
    d["problems"] = d.get("problems") or []
    return jsonable(d)


def _store_errors() -> tuple[type, type] | None:
    """The store's exception types, if the store was imported (else none can be raised)."""
    store, migrations = sys.modules.get("backend.store"), sys.modules.get("backend.migrations")
    if store is None or migrations is None:
        return None
    return store.StoreUnavailable, migrations.SchemaError


def _describe(e: BaseException, prog: str, subject: str | None):
    """(error body, stderr lines, exit code) of a known error, or None."""
    if isinstance(e, CalibError):
        lines = [f"error: {e.message}"]
        if e.hint:
            lines.append(f"hint: {e.hint}")
        lines += [f"  {p.get('path', '')}: {p.get('message', '')}"
                  for p in e.fields.get("problems", []) or []]
        fix = e.fields.get("fix")
        if fix:
            lines.append(f"fix: {fix['label']['message']} — run again with --apply-fix to "
                         "apply it")
        return error_body(e), lines, EXIT_REFUSED
    if isinstance(e, CommandError):
        body = {"code": e.code, "message": e.message, "params": {}, "hint": e.hint,
                "problems": []}
        lines = [f"{prog}: {e.message}"] + ([f"  {e.hint}"] if e.hint else [])
        return body, lines, e.exit_code
    store_errors = _store_errors()
    if store_errors and isinstance(e, store_errors[0]):
        msg = f"cannot reach {e.where or 'the database'}: {e.reason}"
        return ({"code": "store_unavailable", "message": msg, "params": {}, "hint": "",
                 "problems": [], "reason": e.reason}, [f"{prog}: {msg}"], EXIT_REFUSED)
    if store_errors and isinstance(e, store_errors[1]):
        return ({"code": e.code, "message": str(e), "params": {}, "hint": "", "problems": [],
                 "db_version": e.db_version, "code_version": e.code_version},
                [f"{prog}: {e}"], EXIT_REFUSED)
    if isinstance(e, OSError):
        msg = str(e) if e.filename or not subject else f"{subject}: {e}"
        return error_body(CalibError(msg, hint="check the path")), [f"error: {msg}"], \
            EXIT_REFUSED
    return None


def report(e: BaseException, *, prog: str = "gantrycal", as_json: bool = False,
           refused_exit: int = EXIT_REFUSED, subject: str | None = None) -> int:
    """Print a known error (stderr lines, or with ``as_json`` one JSON object on stdout) and
    return its exit code; ``refused_exit`` replaces 2 for commands with their own refusal code
    (``inspect``: 1). An unknown exception is re-raised."""
    known = _describe(e, prog, subject)
    if known is None:
        raise e
    body, lines, code = known
    if as_json:
        print(json.dumps({"error": body}))
    else:
        print("\n".join(lines), file=sys.stderr)
    return refused_exit if code == EXIT_REFUSED else code


def run(args) -> int:
    """Run the parsed command ``args.run(args)``; a known error becomes its refusal."""
    try:
        return int(args.run(args) or 0)
    except Exception as e:  # report() re-raises what it does not know (a bug)
        return report(e, prog=args.prog, as_json=bool(getattr(args, "json", False)),
                      refused_exit=getattr(args, "refused_exit", EXIT_REFUSED),
                      subject=getattr(args, "path", None) or getattr(args, "file", None))
