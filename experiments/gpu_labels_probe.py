"""Run one ``mjx-reorient`` command with a stack dump every 60 s and on a crash (faulthandler).

Usage: OUT=dir TAG=name python experiments/gpu_labels_probe.py labels ... (see gpu_labels_probe.sh).
"""

import faulthandler
import os
import resource
import sys
import time

from mjx_reorient.cli.main import main

out, tag = os.environ["OUT"], os.environ["TAG"]
stacks = open(f"{out}/stacks_{tag}.txt", "w")  # noqa: SIM115 - open for the whole run
faulthandler.enable(file=stacks, all_threads=True)
faulthandler.dump_traceback_later(60, repeat=True, file=stacks)
t0 = time.perf_counter()
rc = main(sys.argv[1:])
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
print(
    f"{tag} rc={rc} wall_s={time.perf_counter() - t0:.1f} peak_host_rss_gib={rss:.2f}", flush=True
)
