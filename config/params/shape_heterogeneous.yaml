# The heterogeneous object: the right half (x >= 0) is 4x stiffer. The controllers' model
# does not know it (it is built from the nominal stiffness without regions).
/**:
  ros__parameters:
    regions: '[{"kind": "half_plane", "normal": [1.0, 0.0], "offset": 0.0, "stiffness_scale": 4.0}]'
    dt: 0.002               # s: the stiffer half lowers the stable step (about 2.3 ms)
    model_stiffness_scale: 1.0
