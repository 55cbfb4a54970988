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
object on stdout: the API's error body (backend/errors.py) under "error", its ``message`` in
English. The stderr lines are rendered from the catalog in the run's language (cli/say.py:
``--lang``, ``$GANTRYCAL_LANG``). Anything else is a bug and propagates with its traceback.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from calib_core import catalog
from calib_core.errors import CalibError
from calib_core.jsonable import jsonable
from calib_core.messages import english

from .say import lang, say, say_item

EXIT_OK = 0
EXIT_NEGATIVE = 1
EXIT_REFUSED = 2
EXIT_VERIFICATION_FAILED = 3


class CommandError(Exception):
    """A refusal by the command line itself (bad flag combination, port taken, ...).

    A catalog sentence ``message_code`` + ``params`` (and ``hint_code`` + ``hint_params``),
    printed in the run's language as ``PROG: message`` on stderr (the hint on an indented line
    below), or with ``--json`` as the error body with ``code`` and the English ``message``;
    the exit code is ``exit_code``. A text from outside (a library's error) goes in as
    ``message_code="text", params={"text": ...}``.
    """

    def __init__(self, *, message_code: str, params: dict[str, Any] | None = None,
                 hint_code: str | None = None, hint_params: dict[str, Any] | None = None,
                 code: str = "command_refused", exit_code: int = EXIT_REFUSED) -> None:
        self.message_code, self.params = message_code, dict(params or {})
        self.hint_code, self.hint_params = hint_code, dict(hint_params or {})
        self.message = english(message_code, self.params)
        self.hint = english(hint_code, self.hint_params) if hint_code else ""
        super().__init__(self.message)
        self.code, self.exit_code = code, exit_code

    @classmethod
    def wrapping(cls, e: BaseException, *, code: str = "command_refused") -> CommandError:
        """The refusal saying what ``e`` (a library's error) says: its catalog sentence when
        it carries one (``message_code`` + ``params``), else its text."""
        mc, params = getattr(e, "message_code", None), getattr(e, "params", None)
        if mc and catalog.has(mc) and isinstance(params, dict):
            return cls(message_code=mc, params=params, code=code)
        return cls(message_code="text", params={"text": str(e)}, code=code)

    def lines(self, prog: str) -> list[str]:
        """The stderr lines in the run's language."""
        hint = [f"  {say(self.hint_code, **self.hint_params)}"] if self.hint_code else []
        return [f"{prog}: {say(self.message_code, **self.params)}", *hint]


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


def _message_of(e: CalibError) -> str:
    """A core error's message in the run's language (a bundle's problem lines, which its
    English message carries, are printed one by one below it instead)."""
    code = e.fields.get("message_code")
    if code:
        return say_item({"code": code, "params": e.fields.get("params") or {},
                         "message": e.message.split("\n")[0]})
    return e.message


def _hint_of(e: CalibError) -> str:
    items = e.fields.get("hint_items")
    return catalog.render_all(items, lang()) if items else e.hint


def _calib_lines(e: CalibError) -> list[str]:
    lines = [say("cli_error_line", text=_message_of(e))]
    hint = _hint_of(e)
    if hint:
        lines.append(say("cli_hint_line", text=hint))
    lines += [f"  {p.get('path', '')}: {say_item(p)}"
              for p in e.fields.get("problems", []) or []]
    fix = e.fields.get("fix")
    if fix:
        lines.append(say("cli_fix_line", label=say_item(fix["label"])))
    return lines


def _describe(e: BaseException, prog: str, subject: str | None):
    """(error body, stderr lines, exit code) of a known error, or None."""
    if isinstance(e, CalibError):
        return error_body(e), _calib_lines(e), EXIT_REFUSED
    if isinstance(e, CommandError):
        body = {"code": e.code, "message": e.message, "params": e.params, "hint": e.hint,
                "problems": [], "message_code": e.message_code}
        return body, e.lines(prog), e.exit_code
    store_errors = _store_errors()
    if store_errors and isinstance(e, store_errors[0]):
        where = e.where or english("cli_the_database")
        msg = english("cli_store_unreachable", {"where": where, "reason": e.reason})
        line = say("cli_store_unreachable", where=e.where or say("cli_the_database"),
                   reason=e.reason)
        return ({"code": "store_unavailable", "message": msg, "params": {}, "hint": "",
                 "problems": [], "reason": e.reason}, [f"{prog}: {line}"], EXIT_REFUSED)
    if store_errors and isinstance(e, store_errors[1]):
        said = CommandError.wrapping(e)
        params = {} if said.message_code == "text" else said.params
        return ({"code": e.code, "message": str(e), "params": params, "hint": "",
                 "problems": [], "db_version": e.db_version, "code_version": e.code_version},
                said.lines(prog), EXIT_REFUSED)
    if isinstance(e, OSError):
        msg = str(e) if e.filename or not subject else f"{subject}: {e}"
        err = CalibError(msg, hint_code="cli_hint_check_path")
        return error_body(err), [say("cli_error_line", text=msg)], EXIT_REFUSED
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
