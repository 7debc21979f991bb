"""What every command shares: exit statuses, the parser, progress, overrides, the plan."""

from __future__ import annotations

import argparse
import signal
import sys
import time

from soapy_pwfs.config import load_config
from soapy_pwfs.config.loader import number_from_text
from soapy_pwfs.config.profiles import shortened_burn_in
from soapy_pwfs.config.strict_yaml import load_text, short_repr
from soapy_pwfs.errors import ConfigError
from soapy_pwfs.interfaces import preflight
from soapy_pwfs.runtime import stop_requests

EXIT_OK = 0


EXIT_INTERNAL = 1


EXIT_USAGE = 2


EXIT_OUTPUT = 3


EXIT_SIGINT = 130


EXIT_SIGTERM = 143


class UsageError(ConfigError):
    """A bad command-line argument (argparse's own errors become this)."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block) that exit 2 through main()."""

    def error(self, message: str):
        raise UsageError("", f"{message} (see '{self.prog} --help')")


class Progress:
    """A small progress bar on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, label: str, stream=None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.start = time.perf_counter()
        self._last = -1.0
        self._last_decile = -1

    def __call__(self, done: int, total: int, extra: str = "") -> None:
        stop_requests.honour()  # a safe point: set-up steps report here too
        now = time.perf_counter()
        frac = done / max(total, 1)
        elapsed = now - self.start
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        text = f"{self.label} {done}/{total} [{elapsed:5.1f}s, eta {eta:5.1f}s] {extra}"
        if self.tty:
            if now - self._last > 0.2 or done == total:
                bar = "#" * int(30 * frac)
                self.stream.write(f"\r{self.label} [{bar:<30}] {text[len(self.label) + 1 :]}")
                self._last = now
                if done == total:
                    self.stream.write("\n")
                self.stream.flush()
        else:
            decile = int(10 * frac)
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()


def yaml_value(key: str, text: str, option: str = "--set"):
    """A value typed on the command line, read as YAML (``1e-6`` is a number).

    Read by the configuration's own strict reader: bounded size and aliases, and an
    error that names ``key`` and quotes the value cut short.
    """
    value = load_text(text, f"{option} value {short_repr(text)}", key)
    return number_from_text(value)


def parse_overrides(pairs: list[str], option: str = "--set") -> dict:
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(option, f"{pair!r}: an override must look like section.key=value")
        out[key] = yaml_value(key, value, option)
    return out


def warn(line: str) -> None:
    print(f"soapy_pwfs: warning: {line}", file=sys.stderr)


def _burn_in_within(path: str, overrides: dict) -> None:
    """``--frames`` no longer than the configuration's burn-in: a fifth of the frames
    (as sweeps do), with a warning, so ``run NAME --frames 50`` of a shipped
    configuration runs instead of stopping on ``loop.burn_in_frames``."""
    frames = overrides["loop.frames"]
    others = {k: v for k, v in overrides.items() if k != "loop.frames"}
    burn = load_config(path, others).loop.burn_in_frames
    if frames > burn:
        return
    overrides["loop.burn_in_frames"] = shortened_burn_in(frames)
    warn(
        f"--frames {frames} is not more than loop.burn_in_frames ({burn}): the burn-in is "
        f"{shortened_burn_in(frames)} frames (a fifth, as in sweeps); --set "
        "loop.burn_in_frames=N chooses"
    )


def load_plan_of(args, allocates: bool = True):
    """The plan of the command's configuration (``--set``, ``--frames``, ``--seed``
    applied), checked and with its warnings printed, before anything is built; for a
    command that builds (``allocates``), the set-up's memory estimate checked too."""
    from soapy_pwfs.assembly import load_plan

    overrides = parse_overrides(getattr(args, "set", []))
    if getattr(args, "frames", None) is not None:
        overrides["loop.frames"] = args.frames
        if args.frames > 0 and "loop.burn_in_frames" not in overrides:
            _burn_in_within(args.config, overrides)
    if getattr(args, "seed", None) is not None:
        overrides["seed"] = args.seed
    plan = load_plan(args.config, overrides)
    preflight.check_resources(plan.config)
    if allocates:
        preflight.check_setup_memory(plan)
        preflight.check_photon_flux(plan)
    for line in plan.warnings:
        warn(line)
    return plan


def interrupted_status() -> int:
    return EXIT_SIGTERM if signal.SIGTERM in stop_requests.noted() else EXIT_SIGINT


def add_set_option(parser: argparse.ArgumentParser, help_text: str) -> None:
    """The repeatable ``--set KEY=VALUE`` override shared by several commands."""
    parser.add_argument("--set", action="append", metavar="KEY=VALUE", help=help_text)


def with_config(p: argparse.ArgumentParser, required: bool = True) -> None:
    if required:
        p.add_argument(
            "config",
            help="YAML configuration, or a shipped name (e.g. mkid_500_1700: see "
            "'soapy_pwfs examples')",
        )
    add_set_option(p, "override a key, e.g. --set photometry.magnitude=12")


#: Longest error line (characters): no value's repr turns it into pages.
MAX_ERROR_CHARS = 400


def _printable(text: str) -> str:
    """``text`` with control characters (a terminal's escape sequences) as ``\\xNN``."""
    return "".join(
        c if c.isprintable() or c == " " else c.encode("unicode_escape").decode("ascii")
        for c in text
    )


def one_line(text: str) -> str:
    line = _printable(" ".join(str(text).split())) or "(no message)"
    if len(line) > MAX_ERROR_CHARS:
        line = f"{line[:MAX_ERROR_CHARS]}... (cut: {len(line)} characters)"
    return line
