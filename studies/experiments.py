"""`python -m studies.experiments table3|table4 ...`: `platoon study` without `platoon`.

The same arguments and outputs as `platoon study table3|table4` (`studies.cli.study_main`);
the studies themselves are in `studies.cases`, `studies.runner`, `studies.tables`,
`studies.outputs` and `studies.figures`.
"""

from __future__ import annotations

import sys

from studies.cli import study_main

if __name__ == "__main__":
    sys.exit(study_main(sys.argv[1:], prog="python -m studies.experiments"))
