"""What the tests and benchmarks compare the co-simulation with, kept out of the FMUs (fmus/build.py stages
models/, ports/ and fmus/, not this package):

- harness.py: the monolithic reference and the two-level driver on a CoupledBody, with their loads;
- schemes.py: the Norton port's comparison variants (the "end" consumer with its drift correction, the
  paper's static modes, the mean-force scheme without its spring or its trend);
- body.py: the monolithic reference under a tool, offering the fine mesh unit's tool port.
"""
