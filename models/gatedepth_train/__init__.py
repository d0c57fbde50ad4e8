"""Training, export and quantisation of the Gated2Depth generator (PyTorch; not a runtime dependency).

Laid out like monodepth2: ``options`` (every knob), ``trainer`` (the loop), ``layers`` (losses),
``networks/`` (one module per network), ``datasets/`` (one module per data source), plus
``render`` (differentiable measurement model for stage 3), ``export`` and ``quantize``.
Run from the repository root as ``PYTHONPATH=models python -m gatedepth_train.train --help``.
"""
