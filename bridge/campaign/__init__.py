"""Campaigns: many seeded flights with spread parameters, on Dask distributed (issue 13).

- `spec`: campaign files (`campaigns/*.yaml`) and the flights they describe (`FlightTask`, plain data).
- `draw`: the distributions and the seeded draw of each flight's perturbations.
- `perturb`: the perturbation names and how each changes the mission or the flown plant.
- `task`: one flight on a worker (`run_flight`), the same path as `tiltrotor fly --set`.
- `run`: the Dask driver (embedded LocalCluster or an external scheduler), progress, resume.
- `results`: flattened rows, the crash-safe row log, `results.parquet`.
- `report`: `DIR/report/` (figures, success rates, the worst flights with their re-fly commands).
"""
