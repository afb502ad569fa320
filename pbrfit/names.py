"""The names of pbrfit's choices and its limits, importable without JAX: the command line
builds its help from them, so that ``pbrfit --help`` answers at once.

Each is re-exported by the module that implements it (``brdf.GEOMETRIES``, ``fit.SCALES``...).
"""

#: Parametrisations of a material: albedo/metallic/roughness or F0/diffuse/roughness.
MODELS = ("metallic", "specular")
#: The selectable shadowing-masking terms.
GEOMETRIES = ("schlick-ggx", "smith-ggx")
#: Camera unknowns a fit can solve for: none, one exposure, or one scale per channel.
SCALES = ("none", "exposure", "white-balance")
#: Losses: plain least squares, or robust ones solved by iteratively reweighted least squares.
LOSSES = ("linear", "huber", "cauchy")
#: Smallest GGX alpha (as in Mitsuba 3): keeps the NDF finite as roughness -> 0.
ALPHA_MIN = 1e-3
