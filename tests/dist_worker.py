"""One process of a distributed run through the Python API (used by tests/test_distributed.py
and benchmarks/bench_distributed.py):

    python tests/dist_worker.py '{"argv": [...montecarlo flags...], "stop_after": 1,
                                  "resume": false}'

joins the run from JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID
(tuning.store.distributed.initialize), builds the study exactly as ``wmr montecarlo``
does from ``argv`` and runs ``run_study``; process 0 prints one JSON line
{"summary": ..., "timing": ...} (summary null when stopped early)."""

import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def main(spec: dict) -> int:
    from tuning.store import distributed as D

    D.initialize(timeout_s=spec.get("timeout_s", 60))
    import jax

    from tuning.cli import build_parser
    from tuning.cli import montecarlo as cli_mc
    from tuning.store.files import jsonable
    from tuning.studies import montecarlo as MC

    args = build_parser().parse_args(["montecarlo", *spec["argv"]])
    study = cli_mc.build(args)
    with D.peer_errors():
        s = MC.run_study(
            study,
            args.out,
            resume=spec.get("resume", False),
            progress=False,
            sens_n=args.sens_n,
            plots=False,
            stop_after=spec.get("stop_after"),
        )
    if jax.process_index() == 0:
        time.sleep(spec.get("sleep_after_s", 0))  # a process 0 slow to write its outputs
        timing = None if s is None else s.pop("timing")
        print(json.dumps(jsonable({"summary": s, "timing": timing})), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(json.loads(sys.argv[1])))
