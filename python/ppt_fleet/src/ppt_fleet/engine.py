"""Where the tasks run: Ray (a local instance or a running cluster), or a local process pool.

Both take a task spec, run `task.run_task` on it somewhere, and hand back its result; retries and
reporting are the driver's (`cli.py`), so the two behave the same.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import time
import traceback

from .task import run_task


def _crash_result(spec: dict, err: str) -> dict:
    now = time.time()
    return {
        "bag": spec["bag"], "log": spec["log"], "source": spec["source"]["name"],
        "attempt": spec.get("attempt", 1), "status": "failed", "error": err,
        "started": now, "finished": now, "seconds": 0.0,
    }


class LocalEngine:
    name = "local"

    def __init__(self, workers: int):
        self.cpus = workers
        self.pool = cf.ProcessPoolExecutor(max_workers=workers)
        self.pending: dict[cf.Future, dict] = {}
        self.address = None

    def capacity(self) -> int:
        return 4 * self.cpus

    def submit(self, spec: dict) -> None:
        self.pending[self.pool.submit(run_task, spec)] = spec

    def wait(self) -> list[dict]:
        done, _ = cf.wait(list(self.pending), return_when=cf.FIRST_COMPLETED)
        out = []
        for fut in done:
            spec = self.pending.pop(fut)
            try:
                out.append(fut.result())
            except Exception as e:  # the pool process died
                out.append(_crash_result(spec, f"worker process failed: {type(e).__name__}: {e}"))
        return out

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)


class RayEngine:
    name = "ray"

    def __init__(self, address: str | None, num_cpus: int | None, cpus_per_task: float,
                 ship_code: bool, node_ip: str | None):
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        import ray

        self.ray = ray
        kwargs = dict(include_dashboard=False, logging_level="WARNING", log_to_driver=True)
        if ship_code:
            import ppt_fleet

            kwargs["runtime_env"] = {"py_modules": [os.path.dirname(ppt_fleet.__file__)]}
        if node_ip:
            kwargs["_node_ip_address"] = node_ip
        if address:
            ray.init(address=address, **kwargs)
        else:
            ray.init(num_cpus=num_cpus or os.cpu_count(), **kwargs)
        self.address = address or "local"
        self.cpus_per_task = cpus_per_task
        self.cpus = int(ray.cluster_resources().get("CPU", 0))
        if self.cpus < cpus_per_task:
            raise RuntimeError(
                f"the Ray cluster has {self.cpus} CPUs, fewer than --cpus-per-task {cpus_per_task}"
            )
        # Retries are the driver's, so Ray's own are off: a task's result is one attempt.
        self.fn = ray.remote(run_task).options(num_cpus=cpus_per_task, max_retries=0)
        self.pending: dict = {}

    def capacity(self) -> int:
        return max(8, int(4 * self.cpus / self.cpus_per_task))

    def submit(self, spec: dict) -> None:
        self.pending[self.fn.remote(spec)] = spec

    def wait(self) -> list[dict]:
        ready, _ = self.ray.wait(list(self.pending), num_returns=1)
        # Take whatever else is finished too.
        ready_set = set(ready)
        rest = [r for r in self.pending if r not in ready_set]
        more = self.ray.wait(rest, num_returns=len(rest), timeout=0)[0] if rest else []
        out = []
        for ref in ready + more:
            spec = self.pending.pop(ref)
            try:
                out.append(self.ray.get(ref))
            except Exception as e:  # the worker died, or the task could not be run at all
                msg = f"Ray task failed: {type(e).__name__}: {e}"
                out.append(_crash_result(spec, msg.strip()[-2000:]))
        return out

    def close(self) -> None:
        try:
            self.ray.shutdown()
        except Exception:
            traceback.print_exc()
