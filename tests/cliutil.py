"""exo called in the test's own process: no interpreter start-up per call."""
from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
from unittest import mock

from exo_cli.main import main
from exo_common.data import CONFIG_DIR_ENV


def exo(*args, config=None, env=None):
    """exo ``args`` called in this process as its console script calls it (sys.exit(main())),
    with ``env`` added to the environment and $EXO_CONFIG_DIR set to ``config``."""
    env = dict(env or {})
    if config is not None:
        env[CONFIG_DIR_ENV] = str(config)
    stdout, stderr = io.StringIO(), io.StringIO()
    sigterm = signal.getsignal(signal.SIGTERM)  # main installs its own
    try:
        with mock.patch.dict(os.environ, env), contextlib.redirect_stdout(stdout), \
                contextlib.redirect_stderr(stderr):
            status = main(list(args))
    except SystemExit as stop:  # argparse's way out
        status = stop.code
    finally:
        signal.signal(signal.SIGTERM, sigterm)
    return subprocess.CompletedProcess(args, status, stdout.getvalue(), stderr.getvalue())
