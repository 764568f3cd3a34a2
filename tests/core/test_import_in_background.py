"""``ident.core.runtime.import_in_background``: a slow import started early in a worker thread
(``hipsim identify`` and ``hipsim pipeline`` start scipy.signal's), so that the caller's own
import later finds the module loaded; a failing import is left to the caller to report."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_module_is_imported_in_a_named_daemon_thread_and_a_failure_is_left_alone():
    code = (
        "import sys\n"
        "from ident.core.runtime import import_in_background\n"
        "assert 'xml.dom.minidom' not in sys.modules\n"
        "t = import_in_background('no_such_module_hipsim', 'xml.dom.minidom')\n"
        "print(t.name, t.daemon)\n"
        "t.join(30)\n"
        "print('xml.dom.minidom' in sys.modules, t.is_alive())\n"
        "try:\n"
        "    import no_such_module_hipsim\n"
        "except ModuleNotFoundError as err:\n"
        "    print('caller sees', type(err).__name__)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=120, check=True)
    assert r.stdout.split("\n")[:3] == ["hipsim-import True", "True False",
                                        "caller sees ModuleNotFoundError"], r.stdout
