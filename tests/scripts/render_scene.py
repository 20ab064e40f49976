"""Top-down SVG of a converted recording's Foxglove scene (no Foxglove app needed): the last
`/map`, `/graph`, `/robots` (positions from `/tf`) and `/belief` SceneUpdates, drawn on the
floor (x right, z down), as the 3D panel shows them from above.

Usage: render_scene.py CONVERTED.mcap OUT.svg
"""
import json
import sys

from mcap.reader import make_reader


def main(path, out):
    entities = {}
    frames = {}
    with open(path, "rb") as f:
        for _s, channel, message in make_reader(f).iter_messages():
            if channel.topic == "/tf":
                t = json.loads(message.data)
                frames[t["child_frame_id"]] = t["translation"]
            elif channel.topic in ("/map", "/graph", "/robots", "/belief"):
                u = json.loads(message.data)
                # Robots are removed when their token goes (the end of a search): draw them
                # at their last pose instead.
                deletions = [] if channel.topic == "/robots" else u["deletions"]
                for d in deletions:
                    if d["type"] == 1:
                        for k in [k for k in entities if k[0] == channel.topic]:
                            del entities[k]
                    else:
                        entities.pop((channel.topic, d["id"]), None)
                for e in u["entities"]:
                    entities[(channel.topic, e["id"])] = e
    scale = 80.0
    items = []
    xs, zs = [], []

    def rgb(c):
        return f"rgb({int(255 * c['r'])},{int(255 * c['g'])},{int(255 * c['b'])})"

    def at(p):
        xs.append(p["x"])
        zs.append(p["z"])
        return p["x"] * scale, p["z"] * scale

    order = ["/map", "/graph", "/belief", "/robots"]
    for (topic, _id), e in sorted(entities.items(), key=lambda kv: order.index(kv[0][0])):
        origin = frames.get(e["frame_id"], {"x": 0, "y": 0, "z": 0}) if e["frame_id"].startswith("robot/") else {"x": 0, "y": 0, "z": 0}
        for c in e["cubes"]:
            p = {k: c["pose"]["position"][k] + origin[k] for k in "xyz"}
            x, z = at(p)
            w, d = c["size"]["x"] * scale, c["size"]["z"] * scale
            items.append(f'<rect x="{x - w / 2:.1f}" y="{z - d / 2:.1f}" width="{w:.1f}" height="{d:.1f}" fill="{rgb(c["color"])}" fill-opacity="{c["color"]["a"]:.2f}"/>')
        for s in e["spheres"]:
            x, z = at(s["pose"]["position"])
            items.append(f'<circle cx="{x:.1f}" cy="{z:.1f}" r="{s["size"]["x"] * scale / 2:.1f}" fill="{rgb(s["color"])}" fill-opacity="0.8"/>')
        for l in e["lines"]:
            pts = l["points"]
            for a, b in zip(pts[::2], pts[1::2]):
                (x1, z1), (x2, z2) = at(a), at(b)
                items.append(f'<line x1="{x1:.1f}" y1="{z1:.1f}" x2="{x2:.1f}" y2="{z2:.1f}" stroke="{rgb(l["color"])}" stroke-width="2"/>')
        for a in e["arrows"]:
            x, z = at(origin)
            items.append(f'<circle cx="{x:.1f}" cy="{z:.1f}" r="9" fill="{rgb(a["color"])}" stroke="black"/>')
        for t in e["texts"]:
            p = {k: t["pose"]["position"][k] + origin[k] for k in "xyz"}
            x, z = at(p)
            size = 10 if topic != "/robots" else 13
            items.append(f'<text x="{x:.1f}" y="{z:.1f}" font-size="{size}" text-anchor="middle" fill="#ddd">{t["text"]}</text>')
    pad = 0.6
    x0, x1 = (min(xs) - pad) * scale, (max(xs) + pad) * scale
    z0, z1 = (min(zs) - pad) * scale, (max(zs) + pad) * scale
    with open(out, "w") as f:
        f.write(f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="{x0:.0f} {z0:.0f} {x1 - x0:.0f} {z1 - z0:.0f}" width="{x1 - x0:.0f}" height="{z1 - z0:.0f}" font-family="sans-serif">\n')
        f.write(f'<rect x="{x0:.0f}" y="{z0:.0f}" width="{x1 - x0:.0f}" height="{z1 - z0:.0f}" fill="#14161a"/>\n')
        f.write("\n".join(items))
        f.write("\n</svg>\n")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
