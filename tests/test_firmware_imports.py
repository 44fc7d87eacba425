"""The firmware imports no Amaranth and no RTL module: only the Signal-free
register description (``hdl.spec``), the standard library and numpy
(DESIGN.md, "Who may import whom")."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Run in a fresh interpreter: a meta-path finder refuses amaranth and every hdl
# module outside hdl.spec, then every firmware module is imported.
_PROBE = textwrap.dedent('''
    import importlib, importlib.abc, pkgutil, sys

    def forbidden(name):
        if name == "amaranth" or name.startswith("amaranth."):
            return True
        return name.startswith("hdl.") and not (name == "hdl.spec" or
                                                name.startswith("hdl.spec."))

    class Refuse(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if forbidden(name):
                raise ImportError(f"firmware may not import {name!r}")
            return None

    sys.meta_path.insert(0, Refuse())
    for probe in ("amaranth", "hdl.regs", "hdl.uart_bridge"):
        try:
            importlib.import_module(probe)
        except ImportError:
            pass
        else:
            raise SystemExit(f"the import blocker let {probe!r} through")

    import firmware
    names = sorted(m.name for m in pkgutil.walk_packages(firmware.__path__, "firmware."))
    for name in names:
        importlib.import_module(name)
    bad = sorted(m for m in sys.modules if forbidden(m))
    if bad:
        raise SystemExit(f"loaded anyway: {bad}")
    print("\\n".join(names))
''')


def test_firmware_imports_only_the_register_description():
    res = subprocess.run([sys.executable, "-c", _PROBE], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr + res.stdout
    imported = set(res.stdout.split())
    # the probe saw the whole firmware, drivers and control laws included
    expected = {f"firmware.{p.stem}" for p in (ROOT / "firmware").glob("*.py")
                if p.stem != "__init__"}
    expected |= {f"firmware.drivers.{p.stem}" for p in (ROOT / "firmware" / "drivers").glob("*.py")
                 if p.stem != "__init__"}
    assert expected <= imported, sorted(expected - imported)
