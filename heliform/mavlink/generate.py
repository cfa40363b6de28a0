"""Generate ``heliform_dialect.py`` from ``heliform.xml`` with pymavlink's mavgen (MAVLink 2, Python).

mavgen resolves ``<include>`` next to the dialect file, so the dialect is copied into a temporary
directory together with the XML files pymavlink ships (``pymavlink/dialects/v20/*.xml``): the
generated module then includes exactly the installed pymavlink's ``common.xml``.

Usage::

    python -m heliform.mavlink.generate           # rewrite heliform/mavlink/heliform_dialect.py
    python -m heliform.mavlink.generate --check   # exit 1 if the checked-in module is out of date
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import tempfile
from pathlib import Path

import pymavlink
from pymavlink.generator import mavgen

__all__ = ["DIALECT_XML", "GENERATED", "generate_source"]

HERE = Path(__file__).resolve().parent
DIALECT_XML = HERE / "heliform.xml"
GENERATED = HERE / "heliform_dialect.py"


def generate_source(xml_path: Path = DIALECT_XML) -> str:
    """The text of the generated Python module for ``xml_path``.

    Raises
    ------
    RuntimeError
        mavgen failed (invalid XML, duplicate ids, ...); the message carries its output.
    """
    shipped = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    with tempfile.TemporaryDirectory(prefix="heliform-mavgen-") as tmp:
        work = Path(tmp)
        for xml in shipped.glob("*.xml"):
            shutil.copy(xml, work / xml.name)
        source = work / "heliform.xml"
        shutil.copy(xml_path, source)
        output = work / "heliform_dialect"
        opts = mavgen.Opts(str(output), wire_protocol="2.0", language="Python", validate=False)
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            ok = mavgen.mavgen(opts, [str(source)])
        generated = output.with_suffix(".py")
        if ok is False or not generated.exists():
            raise RuntimeError(f"mavgen failed on {xml_path}:\n{log.getvalue()}")
        text = generated.read_text()
    # the module names the temporary file it came from: name the repository's file instead
    return text.replace(str(source), "heliform/mavlink/heliform.xml").replace(str(work), "heliform/mavlink")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m heliform.mavlink.generate", description=__doc__.split("\n")[0])
    parser.add_argument("--check", action="store_true", help="only compare with the checked-in module")
    args = parser.parse_args(argv)
    text = generate_source()
    if args.check:
        same = GENERATED.exists() and GENERATED.read_text() == text
        print(f"{GENERATED.name}: {'up to date' if same else 'OUT OF DATE (run python -m heliform.mavlink.generate)'}")
        return 0 if same else 1
    GENERATED.write_text(text)
    print(f"wrote {GENERATED}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
