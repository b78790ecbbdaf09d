"""The runner the pyigtl client scripts share: `python SCRIPT.py path/to/emtrack` runs
each test with the binary and a scratch directory, prints ok/FAIL per test and a
summary line, and exits 0 only if every test passed."""

import importlib.metadata
import sys
import tempfile
import time
import traceback


def run(doc, tests, label):
    if len(sys.argv) != 2:
        print(doc)
        return 2
    emtrack = sys.argv[1]
    passed = failed = 0
    with tempfile.TemporaryDirectory() as directory:
        for test in tests:
            t0 = time.time()
            try:
                test(emtrack, directory)
            except Exception:
                failed += 1
                print("FAIL %s" % test.__name__)
                traceback.print_exc()
            else:
                passed += 1
                print("ok   %s (%.1f s)" % (test.__name__, time.time() - t0))
    print("pyigtl %s%s: %d passed, %d failed"
          % (importlib.metadata.version("pyigtl"), label, passed, failed))
    return 0 if failed == 0 and passed == len(tests) else 1
