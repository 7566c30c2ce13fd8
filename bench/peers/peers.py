#!/usr/bin/python3
"""The peers benchmark: VTK, VolPack and cuboid-render on the same volumes,
views, transfer function, image size and camera fit, alternating renderers
view by view in one session so that machine noise hits all alike.

    peers.py --out DIR --volume RAW [--volume RAW ...] [--frames K]
             [--threads 1,2] [--size WxH] [--views FILE] [--image-view NAME]
             [--no-volpack-raw]

RAW is a headerless uint8 file named name_XxYxZ_uint8.raw (with an optional
name.json sidecar giving "spacing", cuboid's raw convention); every renderer
reads the same bytes. bench/peers/run.sh prepares them and calls this.

Per volume it starts VolPack (classified: vpClassifyVolume once, timed
apart; raw: vpRenderRawVolume) and VTK as servers that keep the volume
loaded, then for each view runs, in this order: VTK at each thread count,
VolPack classified, VolPack raw, cuboid-render at each thread count
(perspective, like VTK) and cuboid-render --ortho on one thread (the
projection VolPack has). Each renders one warm-up frame and K timed frames;
the per-view figure is the median of the K.

Writes DIR/results.json (every frame time) and DIR/results.md, prints the
markdown, and leaves one view's image per renderer in DIR.
"""
import argparse
import hashlib
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
TF = "grey"  # cuboid's preset: 0:0,0,0,0;40:0.157,0.157,0.157,0;255:1,1,1,0.3


def read_views(path):
    views = []
    with open(path) as f:
        for line in f:
            line = line.split("#", 1)[0].split()
            if line:
                views.append((line[0], float(line[1]), float(line[2])))
    return views


def parse_raw(path):
    m = re.match(r"(.*)_(\d+)x(\d+)x(\d+)_uint8\.raw$", os.path.basename(path))
    if not m:
        sys.exit("peers: %s: expected name_XxYxZ_uint8.raw" % path)
    name = m.group(1)
    dims = [int(m.group(i)) for i in (2, 3, 4)]
    spacing = [1.0, 1.0, 1.0]
    side = os.path.join(os.path.dirname(path), name + ".json")
    if os.path.exists(side):
        with open(side) as f:
            spacing = [float(v) for v in json.load(f)["spacing"]]
    return name, dims, spacing


class Server:
    """A renderer process that answers '@@ ' lines on stdout."""

    def __init__(self, label, argv, env=None):
        self.label = label
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True,
                                     bufsize=1, env=env, cwd=ROOT)
        self.ready = self.answer()

    def answer(self):
        while True:
            line = self.proc.stdout.readline()
            if not line:
                sys.exit("peers: %s exited (rc %s)" %
                         (self.label, self.proc.wait()))
            if line.startswith("@@ "):
                f = line.split()
                if f[1] == "error":
                    sys.exit("peers: %s: %s" % (self.label, line.strip()))
                return f[1:]

    def ask(self, command):
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return self.answer()

    def close(self):
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
        except BrokenPipeError:
            pass
        self.proc.wait()


def cuboid_render(raw, az, el, frames, threads, size, out_png, ortho, blend):
    argv = [os.path.join(ROOT, "build", "cuboid-render"), "--volume", raw,
            "--az", repr(az), "--el", repr(el), "--size", size, "--tf", TF,
            "--interp", "linear", "--threads", str(threads),
            "--repeat", str(frames), "-o", out_png]
    # shaded: composite with VTK's lighting (cuboid's shading defaults are
    # VTK's: ambient 0.1, diffuse 0.7, specular 0.2, power 10, headlight)
    argv += ["--blend", "composite", "--shade", "1"] if blend == "shaded" \
        else ["--blend", blend]
    if ortho:
        argv.append("--ortho")
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
    m = re.search(r"render_ms_median=([0-9.]+)", r.stdout)
    if r.returncode != 0 or not m:
        sys.exit("peers: %s failed: %s%s" % (" ".join(argv), r.stdout,
                                              r.stderr))
    return float(m.group(1))


def loadavg():
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def cuboid_version():
    """The commit our binaries were built from (as far as git knows) and
    a hash of cuboid-render, since others may rebuild build/ meanwhile."""
    rev = subprocess.run(["git", "describe", "--always", "--dirty"],
                         cwd=ROOT, capture_output=True, text=True).stdout
    binary = os.path.join(ROOT, "build", "cuboid-render")
    with open(binary, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()[:12]
    built = time.strftime("%Y-%m-%d %H:%M:%S",
                          time.localtime(os.path.getmtime(binary)))
    return {"git": rev.strip(), "cuboid_render_sha256": digest,
            "cuboid_render_built": built}


def check_images(out, name, view, with_raw, volpack):
    """Mean absolute grey difference (0..255) of each peer's image of the
    kept view against ours with the same projection, and a montage."""
    sys.path.insert(0, HERE)
    sys.dont_write_bytecode = True  # no __pycache__ in the source tree
    import images
    p = {who: os.path.join(out, "%s-%s-%s.png" % (name, view, who))
         for who in ("cuboid", "vtk", "cuboid-ortho", "volpack-classified",
                     "volpack-raw")}
    if not os.path.exists(p["cuboid"]):
        return None
    pairs = [("vtk", "cuboid")]
    if volpack:
        pairs += [("cuboid-ortho", "cuboid"),
                  ("volpack-classified", "cuboid-ortho")]
    if volpack and with_raw:
        pairs.append(("volpack-raw", "cuboid-ortho"))
    res = {"view": view, "mean_abs_diff": {}}
    for x, y in pairs:
        res["mean_abs_diff"]["%s vs %s" % (x, y)] = round(
            images.mean_abs_diff(p[x], p[y]), 2)
    res["montage"] = os.path.join(out, "%s-%s-montage.png" % (name, view))
    images.montage(res["montage"],
                   [p["cuboid"], p["vtk"], p["cuboid-ortho"],
                    p["volpack-classified"]] if volpack
                   else [p["cuboid"], p["vtk"]])
    return res


def med(values):
    return statistics.median(values)


def fmt(ms):
    return "%.1f" % ms if ms < 100 else "%.0f" % ms


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--volume", action="append", required=True)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--views", default=os.path.join(HERE, "views.txt"))
    ap.add_argument("--image-view", default="obl1")
    ap.add_argument("--no-volpack-raw", action="store_true")
    # VolPack composites unshaded only: a MIP or shaded run has VTK and
    # cuboid alone
    ap.add_argument("--blend", choices=("composite", "mip", "shaded"),
                    default="composite")
    a = ap.parse_args()
    threads = [int(t) for t in a.threads.split(",")]
    views = read_views(a.views)
    os.makedirs(a.out, exist_ok=True)
    scratch = os.path.join(a.out, "scratch.png")
    vp_bin = os.path.join(ROOT, "build", "peers", "volpack_bench")
    env = dict(os.environ)
    # Mesa's software GL (which only draws VTK's finished image) on one
    # thread, so it does not compete with the ray casters.
    env.setdefault("LP_NUM_THREADS", "1")

    volpack = a.blend == "composite"
    series = ["vtk-%dt" % t for t in threads]
    if volpack:
        series.append("volpack-classified")
    if volpack and not a.no_volpack_raw:
        series.append("volpack-raw")
    series += ["cuboid-%dt" % t for t in threads]
    if volpack:
        series.append("cuboid-ortho-1t")

    results = {"frames": a.frames, "size": a.size, "tf": TF,
               "blend": a.blend,
               "views": [{"name": n, "az": az, "el": el}
                         for n, az, el in views],
               "machine": platform.processor() or platform.machine(),
               "started": time.strftime("%Y-%m-%d %H:%M:%S"),
               "loadavg_start": loadavg(), "cuboid": cuboid_version(),
               "volumes": []}
    t_start = time.time()
    for raw in a.volume:
        name, dims, spacing = parse_raw(raw)
        sys.stderr.write("peers: %s %s\n" % (name, dims))
        vargs = [raw] + [str(d) for d in dims]
        if spacing != [1.0, 1.0, 1.0]:
            vargs += [repr(s) for s in spacing]
        vp_cls = vp_raw = None
        prep_ms = prep_rss = raw_rss = None
        if volpack:
            vp_cls = Server("volpack classified",
                            [vp_bin, "--mode", "classified", "--size",
                             a.size] + vargs)
            prep_ms = float(vp_cls.ready[1].split("=")[1])
            prep_rss = float(vp_cls.ready[2].split("=")[1])
        if volpack and not a.no_volpack_raw:
            vp_raw = Server("volpack raw", [vp_bin, "--mode", "raw",
                                            "--size", a.size] + vargs)
            raw_rss = float(vp_raw.ready[2].split("=")[1])
        vtk_argv = ["xvfb-run", "-a", "-s", "-screen 0 1280x1024x24",
                    "/usr/bin/python3", os.path.join(HERE, "vtk_bench.py"),
                    "--size", a.size, "--blend", a.blend, "--spacing",
                    ",".join(repr(s) for s in spacing), raw] + \
            [str(d) for d in dims]
        vtk = Server("vtk", vtk_argv, env=env)
        vol = {"name": name, "dims": dims, "spacing": spacing,
               "volpack_prep_ms": prep_ms, "volpack_classified_rss_mb":
               prep_rss, "volpack_raw_rss_mb": raw_rss,
               "vtk": vtk.ready[0], "views": []}
        for vname, az, el in views:
            keep = vname == a.image_view

            def png(who):
                return os.path.join(a.out, "%s-%s-%s.png" % (name, vname, who)) \
                    if keep else scratch

            row = {"view": vname, "ms": {}, "frames": {}}
            for t in threads:
                ans = vtk.ask("render %r %r %d %d %s" % (
                    az, el, a.frames, t, png("vtk") if keep else ""))
                i = ans.index("draw")
                wall = [float(v) for v in ans[1:i]]
                draw = [float(v) for v in ans[i + 1:]]
                row["frames"]["vtk-%dt" % t] = draw
                row["frames"]["vtk-%dt-wall" % t] = wall
                row["ms"]["vtk-%dt" % t] = med(draw)
                row["ms"]["vtk-%dt-wall" % t] = med(wall)
            for who, srv in (("volpack-classified", vp_cls),
                             ("volpack-raw", vp_raw)):
                if srv is None:
                    continue
                ans = srv.ask("render %r %r %d %s" % (
                    az, el, a.frames, png(who) if keep else ""))
                ms = [float(v) for v in ans[1:]]
                row["frames"][who] = ms
                row["ms"][who] = med(ms)
            for t in threads:
                row["ms"]["cuboid-%dt" % t] = cuboid_render(
                    raw, az, el, a.frames, t, a.size, png("cuboid"), False,
                    a.blend)
            if volpack:
                row["ms"]["cuboid-ortho-1t"] = cuboid_render(
                    raw, az, el, a.frames, 1, a.size, png("cuboid-ortho"),
                    True, a.blend)
            vol["views"].append(row)
            sys.stderr.write("peers: %s %-5s %s\n" % (
                name, vname, " ".join("%s=%s" % (s, fmt(row["ms"][s]))
                                      for s in series)))
        for s in (vp_cls, vp_raw, vtk):
            if s:
                s.close()
        vol["images"] = check_images(a.out, name, a.image_view, vp_raw,
                                     volpack)
        results["volumes"].append(vol)
    results["elapsed_s"] = round(time.time() - t_start, 1)
    results["loadavg_end"] = loadavg()
    if os.path.exists(scratch):
        os.remove(scratch)

    md = report(results, series, threads)
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write(md)
    sys.stdout.write(md)


def report(results, series, threads):
    heads = {"vtk-1t": "VTK 1t", "vtk-2t": "VTK 2t",
             "volpack-classified": "VolPack classified", "volpack-raw":
             "VolPack raw", "cuboid-1t": "cuboid 1t", "cuboid-2t":
             "cuboid 2t", "cuboid-ortho-1t": "cuboid ortho 1t"}
    # (numerator, denominator): peer time over ours at equal threads and,
    # for VolPack, equal projection too.
    ratios = [("vtk-%dt" % t, "cuboid-%dt" % t) for t in threads]
    ratios += [(p, "cuboid-ortho-1t") for p in ("volpack-classified",
                                                "volpack-raw")
               if p in series]
    if 2 in threads and "volpack-classified" in series:
        ratios.append(("volpack-classified", "cuboid-2t"))
    out = []
    out.append("Per-view median ms of %d frames after a warm-up, %s, "
               "tf %s, blend %s, linear interpolation; started %s, %.0f s "
               "in all; load average %s at the start, %s at the end; git "
               "%s, cuboid-render built %s, sha256 %s.\n"
               % (results["frames"], results["size"], results["tf"],
                  results["blend"],
                  results["started"], results["elapsed_s"],
                  results["loadavg_start"], results["loadavg_end"],
                  results["cuboid"]["git"],
                  results["cuboid"]["cuboid_render_built"],
                  results["cuboid"]["cuboid_render_sha256"]))
    for vol in results["volumes"]:
        d = vol["dims"]
        out.append("\n### %s (%dx%dx%d)\n\n" % (vol["name"], d[0], d[1], d[2]))
        if vol["volpack_prep_ms"] is not None:
            out.append("VolPack preprocessing (vpClassifyVolume): %.0f ms, "
                       "process peak RSS %.0f MB (raw mode: %s MB).\n\n" % (
                           vol["volpack_prep_ms"],
                           vol["volpack_classified_rss_mb"],
                           "%.0f" % vol["volpack_raw_rss_mb"]
                           if vol["volpack_raw_rss_mb"] else "-"))
        else:
            out.append("\n")
        cols = series
        out.append("| view | " + " | ".join(heads[s] for s in cols) +
                   " | " + " | ".join("%s / %s" % (heads[n], heads[m])
                                      for n, m in ratios) + " |\n")
        out.append("|" + " --- |" * (1 + len(cols) + len(ratios)) + "\n")
        for row in vol["views"]:
            ms = row["ms"]
            out.append("| %s | " % row["view"] +
                       " | ".join(fmt(ms[s]) for s in cols) + " | " +
                       " | ".join("%.1f" % (ms[n] / ms[m])
                                  for n, m in ratios) + " |\n")
        col = {s: [r["ms"][s] for r in vol["views"]] for s in cols}
        out.append("| **median over views** | " +
                   " | ".join(fmt(med(col[s])) for s in cols) + " | " +
                   " | ".join("%.1f" % (med(col[n]) / med(col[m]))
                              for n, m in ratios) + " |\n")
        out.append("| **slowest view** | " +
                   " | ".join(fmt(max(col[s])) for s in cols) + " | " +
                   " | ".join("%.1f" % (max(col[n]) / max(col[m]))
                              for n, m in ratios) + " |\n")
        worst = {}
        for n, m in ratios:
            worst["%s/%s" % (n, m)] = min(r["ms"][n] / r["ms"][m]
                                          for r in vol["views"])
        out.append("| **smallest per-view ratio** | " +
                   " | ".join("" for _ in cols) + " | " +
                   " | ".join("%.1f" % worst["%s/%s" % (n, m)]
                              for n, m in ratios) + " |\n")
        im = vol.get("images")
        if im:
            out.append("\nImages of view %s (%s: cuboid, VTK%s); mean "
                       "absolute grey difference, 0-255: %s.\n" % (
                           im["view"], os.path.basename(im["montage"]),
                           ", cuboid --ortho, VolPack classified"
                           if "volpack-classified" in series else "",
                           ", ".join("%s %.2f" % (k, v) for k, v in
                                     im["mean_abs_diff"].items())))
        vol["summary"] = {
            "median": {s: med(col[s]) for s in cols},
            "slowest": {s: max(col[s]) for s in cols},
            "smallest_ratio": worst}
    return "".join(out)


if __name__ == "__main__":
    main()
