"""The documentation stays true: README.md and docs/**/*.md name files that exist, show
``vcnode-app`` command lines that parse, and the README stays a short manual.

- Every relative link ``[text](target)`` exists (relative to the Markdown file), and every
  repository path written in code (inline backticks or fenced blocks, relative to the
  repository root) exists; ``{a,b}`` is expanded and a ``*`` must match at least one file.
  Paths under the ignored output folders (``data/``, ``runs/``, ``out/``, ``recordings/``) are
  what example commands write, so they are not checked.
- Every ``vcnode-app ...`` line of a fenced block is parsed by the real command tree (click's
  ``make_context``, in process: the subcommand exists, every option exists and converts,
  required options are there; nothing runs), and its ``--mpc NAME=VALUE`` settings pass the
  validation that the CLI applies (found through the ``--mpc`` help,
  ``app.commands.mpc_settings``). An inline ``vcnode-app ...`` mention may leave out required
  options; the rest is checked the same way.
- A fenced block marked ``text`` holds commands *as they ran at an older commit* (the
  experiment log names the commit to check out): only their subcommands and option names are
  checked, not their ``--mpc`` settings or paths, which belong to that commit.
- README.md has at most :data:`README_MAX_LINES` lines.
- Every file in ``docs/results/`` and ``docs/img/`` is cited by README.md or the experiments'
  index, ``docs/experiments/README.md`` (what is not cited is not kept).
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README_MAX_LINES = 300
#: folders that example commands write into (ignored by git): paths there are not checked
OUTPUT_DIRS = {"data", "runs", "out", "recordings"}
#: the helpers' working rules (placeholders such as tests/test_yours.py), not user documentation
NOT_CHECKED = {ROOT / "docs" / "HELPERS.md"}
KEPT_DIRS = ("docs/results", "docs/img")
INDEX = ROOT / "docs" / "experiments" / "README.md"

FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```", re.S | re.M)
#: the info string of a fenced block of commands as run at an older commit
HISTORICAL = "text"
INLINE = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
BRACES = re.compile(r"\{([^{}]*,[^{}]*)\}")


def documents() -> list[Path]:
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    return [d for d in docs if d not in NOT_CHECKED]


def split_code(text: str, historical: bool = False) -> tuple[list[str], list[str]]:
    """(fenced blocks, inline code spans outside them) of a Markdown text; the blocks marked
    ``text`` (commands of an older commit) only with ``historical``."""
    fenced = [body for info, body in FENCE.findall(text) if historical or info.strip() != HISTORICAL]
    rest = FENCE.sub("", text)
    return fenced, INLINE.findall(rest)


def expand_braces(token: str) -> list[str]:
    """``a{b,c}d`` -> ``[abd, acd]``, recursively (as the shell does)."""
    m = BRACES.search(token)
    if not m:
        return [token]
    out = []
    for choice in m.group(1).split(","):
        out += expand_braces(token[:m.start()] + choice + token[m.end():])
    return out


def top_level() -> set[str]:
    return {p.name for p in ROOT.iterdir() if p.name not in OUTPUT_DIRS and (not p.name.startswith(".") or p.name == ".ci")}


def repo_paths(code: str, top: set[str]) -> list[str]:
    """Tokens of ``code`` that are repository paths (relative to the root)."""
    found = []
    for raw in code.split():
        token = raw.strip("'\"`()[],;").rstrip(".:")
        if not token or any(c in token for c in "<>…$=") or "..." in token or re.search(r"-v\d+$", token):
            continue  # a placeholder, an assignment or a Gymnasium id (vcnode/MujocoPendulum-v0)
        first = token.split("/", 1)[0]
        if first in top and ("/" in token or (ROOT / token).is_file()):
            found.append(token)
    return found


def missing(path: str, base: Path) -> list[str]:
    """The expansions of ``path`` (relative to ``base``) that name nothing."""
    gone = []
    for p in expand_braces(path):
        if "*" in p or "?" in p:
            if not list(base.glob(p)):
                gone.append(p)
        elif not (base / p).exists():
            gone.append(p)
    return gone


def link_targets(text: str) -> list[str]:
    out = []
    for target in LINK.findall(FENCE.sub("", text)):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL or an anchor on the same page
        out.append(target.split("#", 1)[0])
    return [t for t in out if t]


def test_every_path_written_in_the_docs_exists():
    top, problems = top_level(), []
    for doc in documents():
        text = doc.read_text(encoding="utf-8")
        for target in link_targets(text):
            problems += [f"{doc.relative_to(ROOT)}: link {p}" for p in missing(target, doc.parent)]
        fenced, inline = split_code(text)
        for code in fenced + inline:
            for token in repo_paths(code, top):
                problems += [f"{doc.relative_to(ROOT)}: path {p}" for p in missing(token, ROOT)]
    assert not problems, "missing files:\n" + "\n".join(sorted(set(problems)))


# ----------------------------------------------------------------------------- commands
#: how a command line is checked: every part, no required options (an inline mention), or
#: subcommands and option names only (a ``text`` block: as run at an older commit)
FULL, MENTION, HISTORY = "full", "mention", "history"
PREFIXES = ("vcnode-app ", ".venv/bin/vcnode-app ")


def command_lines(text: str) -> list[tuple[str, str]]:
    """``(command line, how to check it)`` for every ``vcnode-app`` line of a Markdown text
    (a fenced block's continuation lines joined)."""
    lines = []
    for info, block in FENCE.findall(text):
        how = HISTORY if info.strip() == HISTORICAL else FULL
        for line in block.replace("\\\n", " ").splitlines():
            line = line.strip().removeprefix("$ ")
            if line.startswith(PREFIXES):
                lines.append((line, how))
    _, inline = split_code(text)
    lines += [(span, MENTION) for span in inline if span.startswith(PREFIXES)]
    return lines


def mpc_validator():
    """The function that checks ``--mpc`` settings for the CLI, found through the modules the
    ``--mpc`` help names (``app.commands.mpc_settings.HELP``): ``controller_settings(settings,
    system)`` (``vcnode.mpc.tasks``) or ``mpc_config(settings)`` (``vcnode.mpc.controllers``).
    It raises ``ValueError`` for an unknown or invalid setting."""
    from app.commands import mpc_settings

    for name in re.findall(r"\bvcnode(?:\.\w+)+", mpc_settings.HELP):
        parts = name.split(".")
        for i in range(len(parts), 1, -1):
            try:
                module = importlib.import_module(".".join(parts[:i]))
            except ImportError:
                continue
            for fn in ("controller_settings", "mpc_config"):
                if callable(getattr(module, fn, None)):
                    check = getattr(module, fn)
                    takes_system = "system" in inspect.signature(check).parameters
                    return lambda settings, system: check(settings, system) if takes_system else check(settings)
            break
    raise AssertionError(f"no --mpc validator in the modules the --mpc help names: {mpc_settings.HELP!r}")


def check_command(line: str, how: str, root, validate) -> str | None:
    """None if ``line`` parses (``how``: :data:`FULL`, :data:`MENTION` or :data:`HISTORY`),
    else the problem."""
    words = shlex.split(line, comments=True)
    for sep in ("|", "&&", "||", ";", ">"):
        if sep in words:
            words = words[:words.index(sep)]
    args, command, path = words[1:], root, ["vcnode-app"]
    while hasattr(command, "list_commands"):  # a group (typer ships its own click: no isinstance)
        if args == ["--help"]:
            return None
        if not args or args[0].startswith("-"):
            return f"no subcommand after {' '.join(path)!r}"
        name = args.pop(0)
        sub = command.get_command(command.context_class(command), name)
        if sub is None:
            return f"{' '.join(path)} has no subcommand {name!r}"
        command, path = sub, path + [name]
    if "--help" in args:  # eager: it would print the help and exit; check the rest as a mention
        args, how = [a for a in args if a != "--help"], (HISTORY if how == HISTORY else MENTION)
    try:
        ctx = command.make_context(" ".join(path), list(args))
    except Exception as exc:  # click's usage errors (NoSuchOption, BadParameter, MissingParameter)
        if not hasattr(exc, "format_message"):
            raise
        if how == FULL or type(exc).__name__ != "MissingParameter":
            return exc.format_message()
        # a mention may leave out required options; every option it names was parsed already
        ctx = command.make_context(" ".join(path), list(args), resilient_parsing=True)
    if how == HISTORY:
        return None
    for param in command.params:
        if "--mpc" in getattr(param, "opts", ()) and isinstance(ctx.params.get(param.name), (list, tuple)):
            from app.commands.mpc_settings import parse_mpc_settings

            try:
                validate(parse_mpc_settings(list(ctx.params[param.name])), ctx.params.get("system") or "pendulum")
            except ValueError as exc:
                return f"--mpc: {exc}"
    return None


def test_every_vcnode_app_command_in_the_docs_parses():
    import typer.main

    import app.cli

    root = typer.main.get_command(app.cli.cli)
    validate = mpc_validator()
    problems, seen = [], 0
    for doc in documents():
        for line, how in command_lines(doc.read_text(encoding="utf-8")):
            seen += 1
            problem = check_command(line, how, root, validate)
            if problem:
                problems.append(f"{doc.relative_to(ROOT)}: {line}\n    {problem}")
    assert seen > 20, f"only {seen} vcnode-app command lines found: is the extraction broken?"
    assert not problems, "command lines that do not parse:\n" + "\n".join(problems)


@pytest.mark.parametrize("line, how, expected", [
    ("vcnode-app evaluate control --model m --instances 10 --json", FULL, None),
    ("vcnode-app evaluate control --model m --no-such-option 1", FULL, "no such option"),
    ("vcnode-app evaluate control --model m --no-such-option 1", HISTORY, "no such option"),
    ("vcnode-app evaluate control --instances 10", FULL, "--model"),
    ("vcnode-app evaluate control --instances 10", MENTION, None),
    ("vcnode-app train --system pendulum --out runs/x --epochs ten", FULL, "--epochs"),
    ("vcnode-app evaluate contrl --model m", FULL, "no subcommand 'contrl'"),
    ("vcnode-app --help", FULL, None),
    ("vcnode-app evaluate control --model m --mpc sqp_iterations=1", FULL, None),
    ("vcnode-app collect --model m --out data/x.npz --mpc sqp_iterations=2", FULL, None),
    ("vcnode-app evaluate control --model m --mpc no_such_setting=1", FULL, "unknown"),
    ("vcnode-app evaluate control --model m --mpc no_such_setting=1", MENTION, "unknown"),
    ("vcnode-app evaluate control --model m --mpc no_such_setting=1", HISTORY, None),
    ("vcnode-app evaluate control --model m --mpc sqp_iterations=0", FULL, "sqp_iterations"),
    ("vcnode-app evaluate control --model m --mpc sqp_iterations", FULL, "NAME=VALUE"),
    ("vcnode-app record --mpc --out run.rrd", FULL, None),  # record's --mpc is a flag
])
def test_the_command_check_can_fail(line, how, expected):
    """Negative controls: the checker rejects a wrong subcommand, option, value or setting."""
    import typer.main

    import app.cli

    problem = check_command(line, how, typer.main.get_command(app.cli.cli), mpc_validator())
    if expected is None:
        assert problem is None, problem
    else:
        assert problem is not None and expected.lower() in problem.lower(), problem


def test_the_path_check_can_fail(tmp_path):
    top = top_level()
    assert repo_paths("see `docs/results/no-such-file.json` and runs/x/best", top) == ["docs/results/no-such-file.json"]
    assert missing("docs/results/no-such-file.json", ROOT)
    assert missing("docs/img/explorer.png", ROOT) == []
    assert missing("assets/models/{mujoco-pendulum-vcnodeti,no-such-model}", ROOT) == ["assets/models/no-such-model"]
    assert missing("docs/results/*.no-such-extension", ROOT)
    assert link_targets("[a](docs/x.md#part) [b](https://example.org) [c](#top)") == ["docs/x.md"]


# ----------------------------------------------------------------------------- size
def test_the_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


def test_every_kept_result_file_is_cited_by_the_readme_or_the_index():
    cited = set()
    for doc in (ROOT / "README.md", INDEX):
        text = doc.read_text(encoding="utf-8")
        tokens = [t for code in sum(split_code(text), []) for t in repo_paths(code, top_level())]
        tokens += [os.path.relpath(os.path.normpath(doc.parent / t), ROOT) for t in link_targets(text)]
        for token in tokens:
            for p in expand_braces(token):
                cited |= {str(q.relative_to(ROOT)) for q in ROOT.glob(p)} if "*" in p else {p}
    kept = [str(p.relative_to(ROOT)) for d in KEPT_DIRS for p in sorted((ROOT / d).iterdir()) if p.is_file()]
    uncited = [p for p in kept if p not in cited]
    assert not uncited, ("files in docs/results or docs/img that neither README.md nor "
                         "docs/experiments/README.md cites (cite them or delete them):\n" + "\n".join(uncited))
