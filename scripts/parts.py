#!/usr/bin/env python3
"""What the registry holds: every plant model, controller kind and add-on kind with its
package, parameters and configurations, and every plug-in that could not be loaded.

    parts.py [plant|controller|compensator] [--json PATH|-]

See ``docs/extending.md`` and :mod:`hdd_common.registry_cli`.
"""

from __future__ import annotations

import sys

from hdd_common.registry_cli import main

if __name__ == '__main__':
    sys.exit(main())
