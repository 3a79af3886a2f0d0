"""The simulation stage: surface normals steer droplets, which stamp a wet trail (model.md 2-6).

Writes its output only through `pipeline.io` (the frame format); never imports Mitsuba or
`pipeline.render`.
"""
