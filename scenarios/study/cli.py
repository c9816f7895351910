"""Run a robustness study: thousands of servo runs from one study file, results as Parquet.

Usage: uv run scenarios/study.py SPEC.toml --out DIR [--workers N | --scheduler ADDRESS
       [--security FILE]] [--resume]

The study file (:mod:`scenarios.study.spec`; examples in scenarios/studies/) is validated before
anything runs: a bad file ends with exit status 2 and one line naming the key. Runs are
computed in chunks on Dask distributed — a LocalCluster of N worker processes on 127.0.0.1
(default N = the number of cores; ``--workers 0``: in-process, no Dask) or the cluster whose
scheduler is at ADDRESS: ``tls://host:port`` with ``--security FILE`` (TLS, both sides
authenticated by certificates of your CA: docs/studies.md), or ``tcp://host:port`` (neither
encrypted nor authenticated: loopback or a network you trust). Every worker must have the
project installed at the same commit. Each chunk is one Parquet part ``DIR/part-<chunk>.parquet``.
Stopped (Ctrl-C, SIGTERM, a lost worker), ``--resume`` computes only the missing chunks. Then:
``uv run scenarios/study_report.py DIR``.

The security file is TOML, its paths relative to it (PEM files)::

    ca_file = "ca.pem"        # the CA that signed the scheduler's and the workers' certificates
    cert = "client.pem"       # this client's certificate (signed by that CA)
    key = "client-key.pem"    # its private key (optional if it is in cert)
"""

from __future__ import annotations

import argparse
import ipaddress
import re
import sys
import tomllib
from pathlib import Path

from controllers.errors import ConfigurationError, IBVSError
from scenarios.core.cli import OneLineParser, handle_termination, keep_ignoring, out_dir
from scenarios.study.dataset import read_dataset
from scenarios.study.execute import execute
from scenarios.study.spec_file import load_study

_ADDRESS = re.compile(
    r"(?P<scheme>tcp|tls)://(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?)"
    r":(?P<port>[0-9]{1,5})"
)
_SECURITY_KEYS = ("ca_file", "cert", "key")


def scheduler_address(text: str) -> str:
    """argparse type of ``--scheduler``: ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (HOST a name,
    an IPv4 address or a bracketed IPv6 one; 1 ≤ PORT ≤ 65535)."""
    m = _ADDRESS.fullmatch(text)
    ok = m is not None and 1 <= int(m["port"]) <= 65535
    if ok and m["host"].startswith("["):
        try:
            ipaddress.IPv6Address(m["host"][1:-1])
        except ValueError:
            ok = False
    if not ok:
        raise argparse.ArgumentTypeError(
            f"expected tcp://HOST:PORT or tls://HOST:PORT (1 ≤ PORT ≤ 65535), got {text!r}"
        )
    return text


def is_loopback(address: str) -> bool:
    """Whether a valid scheduler address names this machine (localhost, 127.x, ::1)."""
    host = _ADDRESS.fullmatch(address)["host"].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def security_from_file(path: str | Path):
    """The :class:`distributed.security.Security` of a security file (the module docstring):
    the client's TLS files, encryption required. ConfigurationError (one line naming the file)
    if it cannot be read, has unknown or missing keys, or its files do not make a TLS context
    (missing, not PEM, a key that is not the certificate's)."""
    import ssl

    from distributed.security import Security

    source = f"--security {path}"
    try:
        data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ConfigurationError(f"{source}: cannot read the file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigurationError(f"{source}: not UTF-8 text: {exc.reason}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigurationError(
            f"{source}: TOML syntax error: {' '.join(str(exc).split())}"
        ) from None
    for key in data:
        if key not in _SECURITY_KEYS:
            raise ConfigurationError(
                f"{source}: {key}: unknown key; expected ca_file, cert and (optional) key"
            )
    files = {}
    for key in _SECURITY_KEYS:
        if key not in data:
            if key == "key":
                continue
            raise ConfigurationError(f"{source}: {key}: missing; expected a path to a PEM file")
        v = data[key]
        f = Path(path).parent / v if isinstance(v, str) and v else None
        if f is None or not f.is_file():
            raise ConfigurationError(f"{source}: {key} = {v!r}: expected a path to a PEM file "
                                     "(relative to the security file) that exists")  # fmt: skip
        files[key] = str(f)
    sec = Security(tls_ca_file=files["ca_file"], tls_client_cert=files["cert"],
                   tls_client_key=files.get("key"), require_encryption=True)  # fmt: skip
    try:
        sec.get_connection_args("client")  # builds the TLS context: reads and checks the files
    except (OSError, ssl.SSLError, ValueError) as exc:
        msg = " ".join(str(exc).split())
        raise ConfigurationError(
            f"{source}: its files do not make a TLS context ({type(exc).__name__}: {msg}); "
            "expected PEM files: the CA, a certificate it signed and that certificate's key"
        ) from None
    return sec


def _security(text: str):
    try:
        return security_from_file(text)
    except ConfigurationError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


_security.__name__ = "a security file"


def parser() -> OneLineParser:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="the study file")
    p.add_argument("--out", type=out_dir, required=True, help="the data set's folder")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="LocalCluster workers (default: cores; 0: in-process)",
    )
    p.add_argument(
        "--scheduler",
        type=scheduler_address,
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler: tls://HOST:PORT (with --security) or tcp://HOST:PORT",
    )
    p.add_argument(
        "--security",
        type=_security,
        default=None,
        metavar="FILE",
        help="TLS files of this client (TOML: ca_file, cert, key) for a tls:// scheduler",
    )
    p.add_argument("--resume", action="store_true", help="compute only the missing chunks")
    p.add_argument("--progress", action="store_true", help="a progress bar even when not a tty")
    return p


def summary_line(name: str, out: Path, res) -> str:
    """One line: runs, chunks computed / found, time, and the outcome counts."""
    table = read_dataset(out)
    counts: dict[str, int] = {}
    for o in table.column("outcome").to_pylist():
        counts[o] = counts.get(o, 0) + 1
    n = table.num_rows
    shares = ", ".join(
        f"{k} {100 * v / n:.1f} %" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])
    )
    return (
        f"{name}: {n} runs; {res.computed} chunks computed, {res.skipped} already done, in "
        f"{res.seconds:.1f} s; {shares} → {out}"
    )


def _check_args(args) -> None:
    if args.workers is not None and args.workers < 0:
        raise IBVSError(f"--workers must be ≥ 0, got {args.workers}")
    if args.workers is not None and args.scheduler is not None:
        raise IBVSError("--workers and --scheduler exclude each other")
    tls = args.scheduler is not None and args.scheduler.startswith("tls://")
    if tls and args.security is None:
        raise IBVSError(f"--scheduler {args.scheduler}: a tls:// scheduler needs --security FILE")
    if args.security is not None and not tls:
        raise IBVSError("--security is for a tls:// scheduler (--scheduler tls://HOST:PORT)")


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    try:
        _check_args(args)
        spec = load_study(args.spec)
    except IBVSError as exc:
        p.error(str(exc))
    if args.scheduler is not None and args.security is None and not is_loopback(args.scheduler):
        print(f"{p.prog}: warning: {args.scheduler} is neither encrypted nor authenticated; "
              "beyond this machine use tls:// with --security (docs/studies.md)",
              file=sys.stderr)  # fmt: skip
    handle_termination()
    try:
        return _execute(p, args, spec)
    finally:
        keep_ignoring()


def _execute(p, args, spec) -> int:
    """Run the study and say how it ended (the exit status)."""
    try:
        res = execute(
            spec,
            args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            security=args.security,
            resume=args.resume,
            progress=True if args.progress else None,
        )
    except IBVSError as exc:
        print(f"{p.prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{p.prog}: error: {type(exc).__name__}: {' '.join(str(exc).split())}",
              file=sys.stderr)  # fmt: skip
        return 1
    if res.interrupted:
        print(
            f"{p.prog}: interrupted; {res.computed + res.skipped} of {len(spec.chunks())} chunks "
            f"in {args.out}; finish with --resume",
            file=sys.stderr,
        )
        return 130
    try:
        print(summary_line(spec.name, args.out, res))
    except IBVSError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    return 0
