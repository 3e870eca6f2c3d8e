"""goatlab: 3D body measurement of dairy goats from depth cameras.

Frames and units: metres in the model frame (+Z up, +X toward the head, +Y to the goat's left);
everything a person reads (measurements, errors) is in millimetres.
"""

__version__ = "0.1.0"
