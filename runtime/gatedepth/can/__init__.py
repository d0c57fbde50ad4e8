"""CAN side of gatedepth: the DBC, SecOC authentication, CanTSyn time sync, candump logs, configuration.

The DBC (hw/can/gatedepth.dbc) is the one definition of every message; the firmware's C codec is
generated from it and both sides are tested against the same golden vectors.
"""
