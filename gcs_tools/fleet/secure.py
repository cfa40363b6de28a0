"""``heli-fleet secure DIR --fleet FLEET.toml``: a fleet's Zenoh credentials, CA and router certificate.

Writes ``DIR`` with :func:`heliform.zenoh_security.write_security_dir` (every file 0600, nothing
overwritten: a folder that already holds one of the files is an error) for the fleet's followers,
its leader and its router, the router certificate naming the hosts of ``[zenoh] connect``. Then
either prints the fleet-file lines to add (``[zenoh.security]``, and ``tls/`` endpoints), or,
with ``--apply``, writes them into the fleet file itself and checks that it loads.

``heli-fleet up --secure`` does the same for the fleet file it generates (:func:`secure_fleet`
with ``apply=True``, the folder ``zenoh-secure`` beside it, reused when it is already complete).
"""

from __future__ import annotations

import os
from pathlib import Path

from heliform.fleet import load_fleet
from heliform.zenoh_security import endpoint_hosts, security_section, write_security_dir

__all__ = ["DEFAULT_DIR", "secure_fleet", "secure_generated_fleet", "with_tls_endpoints"]

#: Where ``heli-fleet up --secure`` keeps a generated fleet's secrets (beside the fleet file).
DEFAULT_DIR = "zenoh-secure"


def with_tls_endpoints(text: str) -> str:
    """A fleet file's text with ``[zenoh]``'s ``tcp/`` endpoints turned into ``tls/`` (a ``[zenoh]``
    table with the default endpoints over TLS is added when there is none)."""
    out, table = [], ""
    found = False
    for line in text.splitlines(keepends=True):
        stripped = line.strip()
        if stripped.startswith("[") and not stripped.startswith("[["):
            table = stripped.strip("[]").strip()
            found = found or table == "zenoh"
        if table == "zenoh":
            line = line.replace('"tcp/', '"tls/').replace("'tcp/", "'tls/")
        out.append(line)
    result = "".join(out)
    if not found:
        result = result.rstrip("\n") + '\n\n[zenoh]\nconnect = ["tls/127.0.0.1:7447"]\n' \
                                       'router_listen = ["tls/127.0.0.1:7447"]\n'
    return result


def secure_fleet(fleet_path: str | Path, directory: str | Path, tls: bool = True, acl: bool = True,
                 apply: bool = False) -> tuple[list[Path], str]:
    """Write a fleet's security folder; return the files written and the fleet-file lines for it.

    Parameters
    ----------
    fleet_path : str or Path
        The fleet file (its followers, leader, prefix and router hosts are used; a
        ``[zenoh.security]`` table it already has is not checked).
    directory : str or Path
        The folder to write (relative paths: to the current directory).
    tls, acl : bool
        Write the CA and router certificate (and ``tls = true``); ``acl = true``.
    apply : bool
        Also write the lines into the fleet file (its ``[zenoh]`` endpoints become ``tls/``) and
        check that it loads. Refused when it already has a ``[zenoh.security]`` table.

    Returns
    -------
    written : list of Path
        The files written.
    lines : str
        What the fleet file needs: the ``[zenoh.security]`` table, preceded by the ``[zenoh]``
        endpoints over ``tls/`` when they are not yet.

    Raises
    ------
    FileExistsError
        One of the folder's files exists.
    ValueError
        ``apply`` on a fleet file that already has ``[zenoh.security]``.
    """
    fleet_path = Path(fleet_path)
    fleet = load_fleet(fleet_path, check_security_files=False)
    directory = Path(directory)
    text = fleet_path.read_text(encoding="utf-8")
    has_section = fleet.zenoh_security is not None or "[zenoh.security]" in text
    if apply and has_section:
        raise ValueError(f"{fleet_path} already has a [zenoh.security] table; edit it by hand")
    written = write_security_dir(directory, fleet.system_ids, endpoint_hosts(fleet.zenoh_connect), tls=tls)
    relative = Path(os.path.relpath(directory.resolve(), fleet_path.resolve().parent)).as_posix()
    lines = security_section(relative, tls=tls, acl=acl)
    endpoints = ""
    if tls and any(not e.startswith("tls/") for e in (*fleet.zenoh_connect, *fleet.zenoh_router_listen)):
        def show(values: tuple[str, ...]) -> str:
            return ", ".join(f'"tls/{v.partition("/")[2]}"' for v in values)

        endpoints = (f"[zenoh]\nconnect = [{show(fleet.zenoh_connect)}]\n"
                     f"router_listen = [{show(fleet.zenoh_router_listen)}]\n\n")
    if apply:
        new = with_tls_endpoints(text) if tls else text
        fleet_path.write_text(new.rstrip("\n") + "\n\n" + lines, encoding="utf-8")
        load_fleet(fleet_path)
    return written, endpoints + lines


def secure_generated_fleet(fleet_path: Path, directory_name: str = DEFAULT_DIR) -> Path:
    """Secure a fleet file the launcher has just written (``heli-fleet up --secure``, ``compose --secure``).

    The secrets go to ``directory_name`` beside it; when an earlier run left them there (its
    ``users.txt`` exists) they are reused, not regenerated: the fleet file only gets the lines
    (the launcher checks every process's file before it starts anything). Returns ``fleet_path``.
    """
    from heliform.zenoh_security import USERS_FILE

    directory = fleet_path.parent / directory_name
    if (directory / USERS_FILE).exists():
        fleet_path.write_text(with_tls_endpoints(fleet_path.read_text()) + "\n" + security_section(directory_name))
        load_fleet(fleet_path)
    else:
        secure_fleet(fleet_path, directory, apply=True)
    return fleet_path
