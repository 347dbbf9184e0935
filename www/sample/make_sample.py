"""Cuts the bundled sample out of the LM-O scene in ../shared (run once; the output is committed).

Two views of object 5 (can), BOP images 1107 (reference) and 79 (query), each cut to a 288x288 window
around the object so the sample stays small; K is shifted by the window origin, so every result on the
sample equals the result on the full frames.
"""
import json, os, sys
from PIL import Image

SRC = os.path.join(os.path.dirname(__file__), "../../../shared/data/lmo-scene2/lmo/test/000002")
OBJ, IMAGES, SIDE = 5, [1107, 79], 288
gt = json.load(open(f"{SRC}/scene_gt.json"))
cam = json.load(open(f"{SRC}/scene_camera.json"))
info = json.load(open(f"{SRC}/scene_gt_info.json"))
out_gt, out_cam, out_info = {}, {}, {}
dst = "test/000002"
for d in ("rgb", "depth_render", "mask_visib"):
    os.makedirs(f"{dst}/{d}", exist_ok=True)
for im in IMAGES:
    k = str(im)
    i = [j for j, e in enumerate(gt[k]) if e["obj_id"] == OBJ][0]
    x, y, w, h = info[k][i]["bbox_visib"]
    x0 = min(max(x + w // 2 - SIDE // 2, 0), 640 - SIDE)
    y0 = min(max(y + h // 2 - SIDE // 2, 0), 480 - SIDE)
    box = (x0, y0, x0 + SIDE, y0 + SIDE)
    Image.open(f"{SRC}/rgb/{im:06d}.png").crop(box).save(f"{dst}/rgb/{im:06d}.png", optimize=True)
    Image.open(f"{SRC}/depth_render/{im:06d}.png").crop(box).save(f"{dst}/depth_render/{im:06d}.png", optimize=True)
    Image.open(f"{SRC}/mask_visib/{im:06d}_{i:06d}.png").crop(box).save(f"{dst}/mask_visib/{im:06d}_000000.png", optimize=True)
    K = list(cam[k]["cam_K"])
    K[2] -= x0
    K[5] -= y0
    out_cam[k] = {"cam_K": K, "depth_scale": cam[k]["depth_scale"]}
    out_gt[k] = [gt[k][i]]
    # The boxes shifted into the window (the web app's preset boxes: bbox_visib, as `refpose eval --masks box`).
    e = dict(info[k][i])
    for b in ("bbox_obj", "bbox_visib"):
        bx, by, bw, bh = e[b]
        e[b] = [bx - x0, by - y0, bw, bh]
    out_info[k] = [e]
json.dump(out_gt, open(f"{dst}/scene_gt.json", "w"), indent=1)
json.dump(out_cam, open(f"{dst}/scene_camera.json", "w"), indent=1)
json.dump(out_info, open(f"{dst}/scene_gt_info.json", "w"), indent=1)
