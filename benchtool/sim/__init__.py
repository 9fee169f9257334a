"""The offline simulator: single and batched runs, the thesis scenarios.

- core: simulate(plant, params, rule, x0, rate_hz, duration_s, substeps=None, full=True, counts_only=False)
  -> SimResult (.updates, .samples, .run(i), .to_frame(), .final_state); RigidBodyPlant(J, q_desired,
  gyroscopic), StandPlant(stand, reference); summary(res); settling_time.
- scenarios: RunSpec, run(spec) (table3.2 / stand-step, batches with perturbed_inertias), table_3_2(),
  format_table(), THESIS_TABLE_3_2.
- report: simulation_report(out_dir, fast=False, variant="corrected") -> summary dict (figures 3.1-3.5,
  Table 3.2), write_timeseries_csv / read_timeseries_csv (provenance header), run_provenance.
- figures: plot_run(res, path, title).
See docs/simulate.md.
"""
