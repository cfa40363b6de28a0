"""Zenoh deployment security: user-password authentication, per-key access control and TLS.

A fleet file turns it on with a ``[zenoh.security]`` table (``docs/security.md``)::

    [zenoh.security]
    credentials_dir = "zenoh-secure"          # users.txt (the router's) + one <user>.cred per process
    acl = true                                # each process may put only its own keys (default: true)
    tls = true                                # every endpoint tls/HOST:PORT (default: false)
    ca_file = "zenoh-secure/ca.pem"           # the CA every client verifies the router with
    router_cert_file = "zenoh-secure/router.pem"
    router_key_file = "zenoh-secure/router.key"
    audit = true                              # the router counts and logs denied messages (default: acl)

``heli-fleet secure DIR --fleet FLEET.toml`` writes ``DIR`` (every file mode 0600, nothing
overwritten) and prints the lines above for it:

- ``users.txt``: the router's ``user:password`` dictionary (Zenoh's ``dictionary_file``), one
  line per process of the fleet: ``router``, ``leader``, ``vehicle1`` .. ``vehicleN``;
- ``<user>.cred``: that one process's ``user:password`` (a host gets only the files of the
  processes it runs, so a compromised vehicle host holds no other vehicle's password);
- ``ca.pem``: a fresh CA certificate (its private key is never written: to add a router or
  rotate, generate a new folder); ``router.pem``, ``router.key``: the router's certificate,
  issued by that CA for the hosts of ``[zenoh] connect``, and its private key.

Which file a process needs: the router ``users.txt``, ``router.cred``, ``router.pem`` and
``router.key``; every other process its ``<user>.cred`` and ``ca.pem``. Those are checked when
the process opens its session (:meth:`ZenohSecurity.router_session`,
:meth:`ZenohSecurity.node_session`), with an error naming the fleet file's field and line; the
folder and the CA file are checked when the fleet file is loaded.

:func:`access_control` builds the router's rules from the fleet (default deny): follower ``i``
may put and delete only under ``<prefix>/vehicle/<i>/``, the leader only under
``<prefix>/leader/``, each may declare only its own liveliness token ``<prefix>/alive/<id>``;
every authenticated process may subscribe to, and receive, anything under the prefix.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from heliform.config import ConfigError, Table

__all__ = [
    "CA_FILE",
    "LEADER_USER",
    "ROUTER_CERT_FILE",
    "ROUTER_KEY_FILE",
    "ROUTER_USER",
    "USERS_FILE",
    "CredentialError",
    "SessionSecurity",
    "ZenohSecurity",
    "access_control",
    "endpoint_hosts",
    "fleet_users",
    "node_user",
    "parse_security",
    "read_credential",
    "security_section",
    "write_security_dir",
]

USERS_FILE = "users.txt"
CA_FILE = "ca.pem"
ROUTER_CERT_FILE = "router.pem"
ROUTER_KEY_FILE = "router.key"
CREDENTIAL_SUFFIX = ".cred"
ROUTER_USER = "router"
LEADER_USER = "leader"
#: Validity of the generated certificates, days.
CA_DAYS = 3650
ROUTER_CERT_DAYS = 825


class CredentialError(ValueError):
    """A credential file that cannot be used; the message names the file, never the password."""


def node_user(system_id: int, leader_id: int) -> str:
    """Zenoh user name of a process: ``"leader"`` for the leader's id, else ``"vehicle<id>"``."""
    return LEADER_USER if system_id == leader_id else f"vehicle{int(system_id)}"


def fleet_users(followers: Iterable[int]) -> list[str]:
    """Every user of a fleet: the router, the leader, then ``vehicle<i>`` for each follower."""
    return [ROUTER_USER, LEADER_USER, *(f"vehicle{int(i)}" for i in followers)]


def read_credential(path: str | Path) -> tuple[str, str]:
    """``(user, password)`` of a ``<user>.cred`` file (one ``user:password`` line).

    Raises
    ------
    CredentialError
        Unreadable, or not one ``user:password`` line with both parts non-empty.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise CredentialError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    user, sep, password = text.partition(":")
    if not sep or not user or not password or "\n" in text:
        raise CredentialError(f"{path}: expected one line user:password")
    return user, password


@dataclass(frozen=True)
class SessionSecurity:
    """The security settings of one Zenoh session (see :func:`heliform.zenoh_config.zenoh_config`).

    Attributes
    ----------
    user, password : str or None
        Credentials this session presents (``transport.auth.usrpwd``).
    users_file : Path or None
        The ``user:password`` dictionary this session checks its peers against (the router).
    root_ca : Path or None
        CA certificate the session verifies TLS servers with (a client, or a router that
        connects to another).
    listen_cert, listen_key : Path or None
        Certificate and private key served on ``tls/`` listen endpoints (the router).
    access_control : dict or None
        Zenoh's ``access_control`` table (the router; :func:`access_control`).
    """

    user: str | None = None
    password: str | None = None
    users_file: Path | None = None
    root_ca: Path | None = None
    listen_cert: Path | None = None
    listen_key: Path | None = None
    access_control: Mapping[str, Any] | None = None

    def config(self) -> dict[str, Any]:
        """The Zenoh configuration entries: ``{"transport": {...}, "access_control": {...}}``."""
        doc: dict[str, Any] = {}
        usrpwd = {key: value for key, value in (("user", self.user), ("password", self.password),
                                                ("dictionary_file", self.users_file)) if value is not None}
        tls = {key: str(value) for key, value in (("root_ca_certificate", self.root_ca),
                                                  ("listen_certificate", self.listen_cert),
                                                  ("listen_private_key", self.listen_key)) if value is not None}
        transport: dict[str, Any] = {}
        if usrpwd:
            transport["auth"] = {"usrpwd": {key: str(value) for key, value in usrpwd.items()}}
        if tls:
            transport["link"] = {"tls": tls}
        if transport:
            doc["transport"] = transport
        if self.access_control is not None:
            doc["access_control"] = dict(self.access_control)
        return doc


def access_control(prefix: str, followers: Sequence[int], leader_id: int) -> dict[str, Any]:
    """The router's ``access_control`` table for a fleet (default deny).

    Parameters
    ----------
    prefix : str
        Key prefix, ``heliform/<fleet>``.
    followers : sequence of int
        Follower system ids (users ``vehicle<i>``).
    leader_id : int
        The leader's system id (user ``leader``).

    Returns
    -------
    dict
        Rules, subjects and policies: each follower and the leader may put and delete under its
        own key (``<prefix>/vehicle/<i>/**``, ``<prefix>/leader/**``) and declare its own
        liveliness token (``<prefix>/alive/<id>``); every user may declare subscribers and
        liveliness subscribers, query liveliness and receive puts, deletes and tokens anywhere
        under the prefix; the ``router`` user (another router of the fleet) may do everything
        under the prefix.
    """
    prefix = prefix.rstrip("/")
    writers = [(f"vehicle{int(i)}", f"{prefix}/vehicle/{int(i)}/**", int(i)) for i in followers]
    writers.append((LEADER_USER, f"{prefix}/leader/**", int(leader_id)))
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for user, keys, system_id in writers:
        rules.append({"id": f"put-{user}", "messages": ["put", "delete"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": [keys]})
        rules.append({"id": f"alive-{user}", "messages": ["liveliness_token"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": [f"{prefix}/alive/{system_id}"]})
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": f"own-{user}", "rules": [f"put-{user}", f"alive-{user}"], "subjects": [user]})
    rules.append({"id": "subscribe", "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                                                  "liveliness_query"],
                  "flows": ["ingress"], "permission": "allow", "key_exprs": [f"{prefix}/**"]})
    rules.append({"id": "receive", "messages": ["put", "delete", "declare_subscriber", "liveliness_token",
                                                "declare_liveliness_subscriber", "liveliness_query", "reply"],
                  "flows": ["egress"], "permission": "allow", "key_exprs": [f"{prefix}/**"]})
    rules.append({"id": "router-all", "messages": ["put", "delete", "declare_subscriber", "liveliness_token",
                                                   "declare_liveliness_subscriber", "liveliness_query", "reply",
                                                   "query", "declare_queryable"],
                  "flows": ["ingress", "egress"], "permission": "allow", "key_exprs": [f"{prefix}/**"]})
    subjects.append({"id": ROUTER_USER, "usernames": [ROUTER_USER]})
    policies.append({"id": "read", "rules": ["subscribe", "receive"], "subjects": [user for user, _, _ in writers]})
    policies.append({"id": "routers", "rules": ["router-all"], "subjects": [ROUTER_USER]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


@dataclass(frozen=True)
class ZenohSecurity:
    """A fleet file's validated ``[zenoh.security]`` table.

    Attributes
    ----------
    credentials_dir : Path or None
        Folder of ``users.txt`` and the ``<user>.cred`` files; None: no authentication.
    acl : bool
        Access control on the router (needs ``credentials_dir``).
    tls : bool
        Every endpoint is ``tls/``; the router serves ``router_cert_file``, clients verify it
        with ``ca_file``.
    ca_file, router_cert_file, router_key_file : Path or None
        TLS files (all three set when ``tls``).
    audit : bool
        The router counts and logs the messages its access control denies.
    source : str
        The fleet file, for messages.
    lines : tuple of (str, int or None)
        Line of each field of the table, for messages.
    """

    credentials_dir: Path | None
    acl: bool
    tls: bool
    ca_file: Path | None
    router_cert_file: Path | None
    router_key_file: Path | None
    audit: bool
    source: str = ""
    lines: tuple[tuple[str, int | None], ...] = field(default=(), compare=False)

    def _error(self, key: str, message: str) -> ConfigError:
        return ConfigError(self.source, dict(self.lines).get(key), f"zenoh.security.{key}", message)

    def _file(self, key: str, path: Path | None) -> Path:
        if path is None or not path.is_file():
            raise self._error(key, f"{path}: no such file (heli-fleet secure writes it)")
        return path

    def credential_file(self, user: str) -> Path:
        """``<credentials_dir>/<user>.cred``."""
        if self.credentials_dir is None:
            raise self._error("credentials_dir", "not set")
        return self.credentials_dir / f"{user}{CREDENTIAL_SUFFIX}"

    def _credential(self, user: str) -> tuple[str, str]:
        path = self._file("credentials_dir", self.credential_file(user))
        try:
            found, password = read_credential(path)
        except CredentialError as exc:
            raise self._error("credentials_dir", str(exc)) from None
        if found != user:
            raise self._error("credentials_dir", f"{path}: holds user {found!r}, expected {user!r}")
        return found, password

    def node_session(self, user: str) -> SessionSecurity:
        """What a client process presents: its credentials and the CA.

        Raises
        ------
        ConfigError
            Its ``<user>.cred`` or the CA file is missing or malformed (naming the field and line).
        """
        name, password = self._credential(user) if self.credentials_dir is not None else (None, None)
        root_ca = self._file("ca_file", self.ca_file) if self.tls else None
        return SessionSecurity(user=name, password=password, root_ca=root_ca)

    def router_session(self, prefix: str, followers: Sequence[int], leader_id: int) -> SessionSecurity:
        """What the router needs: the dictionary, its credentials, certificate and key, the rules.

        Raises
        ------
        ConfigError
            A file it needs is missing or malformed (naming the field and line).
        """
        name = password = users = None
        if self.credentials_dir is not None:
            users = self._file("credentials_dir", self.credentials_dir / USERS_FILE)
            name, password = self._credential(ROUTER_USER)
        tls: dict[str, Path] = {}
        if self.tls:
            tls = {"root_ca": self._file("ca_file", self.ca_file),
                   "listen_cert": self._file("router_cert_file", self.router_cert_file),
                   "listen_key": self._file("router_key_file", self.router_key_file)}
        rules = access_control(prefix, followers, leader_id) if self.acl else None
        return SessionSecurity(user=name, password=password, users_file=users, access_control=rules, **tls)

    def check_files(self, followers: Sequence[int], leader_id: int) -> None:
        """Check every file of every process (one host runs them all: ``heli-fleet up``)."""
        self.router_session("heliform/check", followers, leader_id)
        for system_id in (*followers, leader_id):
            self.node_session(node_user(system_id, leader_id))


_FIELDS = frozenset({"credentials_dir", "acl", "tls", "ca_file", "router_cert_file", "router_key_file", "audit"})


def parse_security(t: Table, base: Path, check_files: bool = True) -> ZenohSecurity | None:
    """Validate a ``[zenoh.security]`` table (empty: None); paths resolve against ``base``.

    ``check_files``: also check that ``credentials_dir`` is a folder and ``ca_file`` a file
    (off while ``heli-fleet secure`` writes them).
    """
    if not t.data:
        return None
    t.reject_unknown(_FIELDS)
    cred_dir = base / t.string("credentials_dir") if "credentials_dir" in t else None
    acl = t.boolean("acl", default=cred_dir is not None)
    tls = t.boolean("tls", default=False)
    if acl and cred_dir is None:
        raise t.error("acl", "= true needs credentials_dir (the access control names users)")
    paths = {key: base / t.string(key) if key in t else None
             for key in ("ca_file", "router_cert_file", "router_key_file")}
    if tls:
        for key, path in paths.items():
            if path is None:
                raise t.error(key, "missing required field (tls = true)")
    elif any(path is not None for path in paths.values()):
        key = next(k for k, p in paths.items() if p is not None)
        raise t.error(key, "set, but tls is not true")
    if check_files:
        if cred_dir is not None and not cred_dir.is_dir():
            raise t.error("credentials_dir", f"{cred_dir}: no such folder (heli-fleet secure writes it)")
        if tls and not paths["ca_file"].is_file():
            raise t.error("ca_file", f"{paths['ca_file']}: no such file (heli-fleet secure writes it)")
    lines = tuple((key, t.line(key)) for key in sorted(_FIELDS))  # an absent field: the table's line
    return ZenohSecurity(credentials_dir=cred_dir, acl=acl, tls=tls, audit=t.boolean("audit", default=acl),
                         source=t.source, lines=lines, **paths)


# ---------------------------------------------------------------------------------------- generation

def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as handle:
        handle.write(data)


def endpoint_hosts(endpoints: Iterable[str]) -> list[str]:
    """Host parts of ``proto/HOST:PORT`` endpoints (brackets of IPv6 removed), in order, once each."""
    hosts: list[str] = []
    for endpoint in endpoints:
        address = endpoint.partition("/")[2].split("#", 1)[0].split("?", 1)[0]
        host = address.rpartition(":")[0].strip("[]")
        if host and host not in hosts:
            hosts.append(host)
    return hosts


def _certificates(hosts: Sequence[str], days_ca: int = CA_DAYS, days_router: int = ROUTER_CERT_DAYS,
                  ) -> tuple[bytes, bytes, bytes]:
    """A fresh CA and a router certificate for ``hosts``: (CA PEM, router PEM, router key PEM)."""
    import datetime

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = datetime.datetime.now(datetime.UTC) - datetime.timedelta(minutes=5)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "heliform fleet CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days_ca))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
          .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP256R1())
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ROUTER_USER)]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now).not_valid_after(now + datetime.timedelta(days=days_router))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(names), critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    pem = serialization.Encoding.PEM
    return (ca.public_bytes(pem), cert.public_bytes(pem),
            key.private_bytes(pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()))


def write_security_dir(directory: str | Path, followers: Iterable[int], router_hosts: Sequence[str] = (),
                       tls: bool = True) -> list[Path]:
    """Write a fleet's credentials (and, with ``tls``, its CA and router certificate) to ``directory``.

    Parameters
    ----------
    directory : str or Path
        Created if needed; must not hold any of the files already.
    followers : iterable of int
        Follower system ids (one ``vehicle<i>.cred`` each).
    router_hosts : sequence of str
        Names and addresses clients reach the router by (the router certificate's subject
        alternative names; ``localhost`` and ``127.0.0.1`` are always added).
    tls : bool
        Also write ``ca.pem``, ``router.pem`` and ``router.key``.

    Returns
    -------
    list of Path
        The files written, every one mode 0600.

    Raises
    ------
    FileExistsError
        One of the files exists (nothing is written then).
    """
    directory = Path(directory)
    users = fleet_users(followers)
    passwords = {user: secrets.token_urlsafe(24) for user in users}
    contents: dict[str, bytes] = {USERS_FILE: "".join(f"{u}:{p}\n" for u, p in passwords.items()).encode()}
    contents.update({f"{u}{CREDENTIAL_SUFFIX}": f"{u}:{p}\n".encode() for u, p in passwords.items()})
    if tls:
        hosts = list(dict.fromkeys([*router_hosts, "localhost", "127.0.0.1"]))
        contents[CA_FILE], contents[ROUTER_CERT_FILE], contents[ROUTER_KEY_FILE] = _certificates(hosts)
    existing = [name for name in contents if (directory / name).exists()]
    if existing:
        raise FileExistsError(f"{directory}: {', '.join(existing)} exist; not overwritten")
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    written = []
    for name, data in contents.items():
        _write_private(directory / name, data)
        written.append(directory / name)
    return written


def security_section(directory: str, tls: bool = True, acl: bool = True) -> str:
    """The ``[zenoh.security]`` lines of a folder written by :func:`write_security_dir`.

    ``directory`` is as the fleet file should name it (relative to the fleet file, or absolute).
    """
    def q(text: str) -> str:
        import json

        return json.dumps(text)

    base = directory.rstrip("/")
    lines = ["[zenoh.security]", f"credentials_dir = {q(base)}", f"acl = {'true' if acl else 'false'}",
             f"tls = {'true' if tls else 'false'}"]
    if tls:
        lines += [f"ca_file = {q(f'{base}/{CA_FILE}')}", f"router_cert_file = {q(f'{base}/{ROUTER_CERT_FILE}')}",
                  f"router_key_file = {q(f'{base}/{ROUTER_KEY_FILE}')}"]
    return "\n".join(lines) + "\n"
