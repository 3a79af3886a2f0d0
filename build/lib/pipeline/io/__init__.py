"""Files in and out, in one place: images and EXR (`images`), the simulation output (`simframes`).

A leaf: imports nothing else of the pipeline and never Mitsuba.
"""
