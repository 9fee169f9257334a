"""Real ArduCopter firmware in the loop: ArduPilot SITL driven by benchtool's stand physics.

- `bench_params`: the bench parameter file benchtool writes for the firmware (documented in docs/sitl.md).
- `json_backend`: SITL's JSON physics interface answered with the plant's physics and scale.
- `firmware`: finding, starting and always stopping the SITL binary in a private working folder.
- `plant`: the whole `benchtool plant --firmware sitl` process (ready line, signals, shutdown order).
"""
