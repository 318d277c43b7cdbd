"""The largest numbers rlsar reads as meant: beyond these a value is a typo, refused naming its key.

Every number in a configuration or a scene is parsed within float range; these
bounds also catch values that are floats but no track or store can have (a
region 1e300 m wide), before they turn into a memory estimate with 300 digits.
"""

MAX_COORDINATE_M = 10_000.0  # [m] any position, bound or height: no store or warehouse is 10 km wide
MAX_SETTING = 1e12  # any other number in a configuration file (the largest default is 9.15e8 Hz)
