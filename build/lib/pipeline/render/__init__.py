"""The render stage: a simulation folder -> Mitsuba scene -> EXR frames.

Reads the simulation only through `pipeline.io` (the frame format); never imports `pipeline.sim`.
"""
