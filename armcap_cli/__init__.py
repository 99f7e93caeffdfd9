"""armcap: model-based arm motion capture from a calibrated stereo pair.

Implements Moeslund & Granum, "Multiple Cues used in Model-Based Human Motion Capture".
"""

__version__ = "0.1.0"
