"""Time one task of a campaign spec in this process (no Dask): wall and CPU seconds of the
mock and of each fit, to size a campaign (CPU s x tasks / cores ~ wall time on an idle
machine; compile is paid once per worker process and shape, then cached).

    .venv/bin/python benchmarks/bench_campaign_task.py examples/campaigns/paper27.toml [--task K]
"""

import argparse
import json
import time

if __name__ == "__main__":
    from jaxcab.campaign import load_spec, run_task

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("spec")
    ap.add_argument("--task", type=int, default=0, help="task index in the spec (default 0)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run tasks K .. K+repeat-1 (the later ones reuse the compiled fits)")
    args = ap.parse_args()
    spec = load_spec(args.spec)
    for k in range(args.task, args.task + args.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        r = run_task(spec.tasks[k].to_dict())
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        fits = {m: {key: f[key] for key in ("time_s", "compile_s", "run_s", "converged",
                                           "sigma_kind")} for m, f in r["fits"].items()}
        print(json.dumps({"task": spec.tasks[k].id, "wall_s": wall, "cpu_s": cpu,
                          "mock_s": r["timings"]["mock_s"], "snr_arc": r["snr_arc"],
                          "p_min": r["p_min"], "fits": fits}, indent=1), flush=True)
