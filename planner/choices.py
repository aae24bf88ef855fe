"""The names a formation can be given, in a spec or on the command line.

Kept free of heavy imports: the command line builds its parser from these before it knows which
command runs, and ``dls --help`` must not wait for numpy or matplotlib.
"""

KINDS = ("text", "shape", "picture", "svg", "mesh", "points")
PLANAR_FILLS = ("fill", "outline")
FILL_CHOICES = PLANAR_FILLS + ("surface", "volume")
DEFAULT_FILL = {
    "text": "fill",
    "shape": "fill",
    "picture": "fill",
    "svg": "outline",
    "mesh": "surface",
    "points": "fill",
}
PIXEL_SELECTIONS = ("foreground", "bright")
PLANES = ("vertical", "horizontal")
