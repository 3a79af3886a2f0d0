"""droplets: water droplets running down structured surfaces, simulated and rendered with Mitsuba 3.

Implements Jonsson & Hast, "Animation of Water Droplet Flow on Structured Surfaces" (SIGRAD 2002);
docs/model.md in the repository is the model as implemented.
"""

import os

# colour-science warns at import that matplotlib is missing; we never plot through it.
os.environ.setdefault("COLOUR_SCIENCE__FILTER_USAGE_WARNINGS", "True")

__version__ = "0.1.0"
