"""Interoperability: FMUs both ways (docs/interop.md).

- ``export.export_controller_fmu`` / ``export.export_plant_fmu``: an mmftc controller or the
  8DOF plant as an FMI 2.0 co-simulation FMU (pythonfmu; ``mmftc export-fmu``);
- ``fmu_controller.FMUController``: a co-simulation FMU as an mmftc controller;
- an FMU as the plant is the scenario's ``[plant]`` table (``mmftc.sim.fmuplant``).

FMPy and pythonfmu are optional (``pip install 'mmftc[fmi]'``); nothing here imports them
until it is used.
"""
