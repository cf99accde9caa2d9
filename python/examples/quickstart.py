"""hemicam from Python: render the prototype's seven cameras, stitch them, and find where
a direction lands in the panorama. Run: python python/examples/quickstart.py"""

import numpy as np

import hemicam

rig = hemicam.Rig.preset("prototype")              # or hemicam.Rig.load("rig.toml")
print(rig, "- optimal tilt for 4:3:", round(hemicam.design_table([6])[0]["tilt_deg"], 2), "deg")

shot = hemicam.simulate(rig, "builtin:lobby", samples=4, perturb_rot_deg=0.5, seed=1)
frames = shot["frames"]                            # 7 arrays, 480 x 640 x 3 uint8
placed = shot["rig"]                               # the rig as it was rendered

table = hemicam.RemapTable(placed, hemicam.Projection.equirect(placed, 2048))
pano = table.apply(frames)                         # 399 x 2048 x 3 uint8, row 0 the zenith
print("panorama", pano.shape, "mean code", round(float(pano.mean()), 1))

# Where does the side camera of face 1 look? Its optical axis, through its virtual camera.
k = placed.camera(2)["K"]
axis = placed.pixel_dirs(2, np.array([[k[0, 2], k[1, 2]]]))
x, y = hemicam.Projection.equirect(placed, 2048).pixels(axis)[0]
print(f"cam2's axis shows at panorama pixel ({x:.1f}, {y:.1f})")
