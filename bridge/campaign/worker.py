"""What a Dask worker keeps between flights: the compiled plant (`bridge.flight.PlantBuilds`).

The driver registers `PlantBuildsPlugin` on every worker (embedded or external); `run_flight`
finds the worker's builds with `worker_builds()`. Flights are the same with or without them.
"""

from __future__ import annotations

from distributed import WorkerPlugin, get_worker

PLUGIN_NAME = "tiltrotor-plant-builds"


class PlantBuildsPlugin(WorkerPlugin):
    """The worker keeps a `PlantBuilds`, so that its flights after the first reuse the compiled plant
    instead of generating its code again (about 1 s a flight)."""

    name = PLUGIN_NAME

    def setup(self, worker) -> None:
        from bridge.flight import PlantBuilds

        self.builds = PlantBuilds()


def worker_builds():
    """The `PlantBuilds` of the Dask worker running this task (None outside a worker)."""
    try:
        worker = get_worker()
    except ValueError:
        return None
    return getattr(worker.plugins.get(PLUGIN_NAME), "builds", None)
