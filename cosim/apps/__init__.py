"""Applications built on the co-simulation core: the paper's reproduction, studies, sweeps, the benchmark.

The core (`cosim.scenario`, `cosim.master`, `cosim.batch`, `cosim.plant_fmu`, `cosim.fmu_host`, `cosim.results`,
`cosim.metrics`, `cosim.noise`) runs one scenario or a batch and writes its results; nothing
in it imports from here. Each module here is one command of `spherebot`.
"""
