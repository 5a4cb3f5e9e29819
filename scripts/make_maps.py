#!/usr/bin/env python3
"""Road-map files for CARLA Town01 and Town02, built from public data.

    scripts/make_maps.py [--source DIR] [--out DIR] [--quiet]
    scripts/make_maps.py --check [--source DIR] [--out DIR] [--quiet]

Reads, from --source (default maps/data/carla):
    town01_planner.txt, town02_planner.txt      CARLA 0.8.4 planner graphs
    town01_spawn_points.csv, town02_spawn_points.csv   index,x,y,yaw_deg (CARLA frame)
    nocrash_routes.csv                          town,split,route,start_index,goal_index
and writes --out/town01.json and --out/town02.json (default maps/data), format
"mas-road-map" version 1, described in maps/data/README.md. Relative paths are taken
from the repository root (the folder above this script), not from the working directory.

The road network is the planner's grid graph. Each grid line (nodes sharing a grid x, or
a grid y) gets one fitted centreline coordinate: every spawn pose is assigned to the road
it lies beside, gives an estimate of its grid line (pose coordinate minus lane_offset times
its right normal), and the grid line's coordinate is the MEAN of its estimates; a line
without poses keeps its grid value. The fit table and residuals are printed.

--check regenerates into a temporary folder and exits 1 if the files in --out differ
from what this script makes (or are missing). Output is deterministic byte for byte.

Standard library only.
"""
import argparse
import csv
import filecmp
import json
import math
import os
import statistics
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

FORMAT = "mas-road-map"
VERSION = 1
SOURCE = ("CARLA 0.8.4 planner graph (carla-simulator/driving-benchmarks "
          "version084/carla/planner), CARLA 0.9.4 spawn points, "
          "NoCrash routes (felipecode/coiltraine)")
FRAME = ("right-handed metres: x = CARLA x, y = -CARLA y; "
         "yaw in degrees counter-clockwise from +x = -CARLA yaw")

LANE_WIDTH = 4.0        # one driving lane per direction, m
LANE_OFFSET = 2.0       # lane centre from road centreline, m
CURB_OFFSET = 4.25      # kerb from centreline: lane 4.0 m + 0.25 m shoulder (8.5 m kerb to kerb)
JUNCTION_SETBACK = 6.5  # straight lanes end this far from a node (turn arcs inside)

PX_PER_NODE = 50.0      # planner: grid unit in pixels
M_PER_PX = 0.1643       # planner: metres per pixel

TOWNS = [("town01", "train"), ("town02", "test")]

OUTLIER_M = 1.0         # a pose further than this from its lane centre is counted


class MapError(Exception):
    pass


def fmt(v):
    """Fixed 3-decimal float, never '-0.000'."""
    s = "%.3f" % v
    return "0.000" if s == "-0.000" else s


# ---------------------------------------------------------------- reading

def read_planner(path):
    with open(path) as f:
        lines = [ln.strip() for ln in f if ln.strip()]
    if len(lines) < 6:
        raise MapError("%s: too short for a planner file" % path)

    def floats(ln):
        return [float(t) for t in ln.replace(" ", "").split(",")]

    world_offset = floats(lines[0])
    map_offset = floats(lines[3])
    grid_size = [int(float(t)) for t in lines[4].replace(" ", "").split(",")]
    edges = []
    for k, ln in enumerate(lines[5:], start=6):
        parts = ln.split()
        if len(parts) != 3:
            raise MapError("%s:%d: expected 'x0,y0 x1,y1 length', got %r" % (path, k, ln))
        a = tuple(int(t) for t in parts[0].split(","))
        b = tuple(int(t) for t in parts[1].split(","))
        edges.append((a, b, int(float(parts[2])), k))
    return world_offset, map_offset, grid_size, edges


def read_spawns(path):
    poses = []
    with open(path) as f:
        for row in csv.DictReader(f):
            poses.append((int(row["index"]), float(row["x"]), float(row["y"]),
                          float(row["yaw_deg"])))
    poses.sort()
    for i, p in enumerate(poses):
        if p[0] != i:
            raise MapError("%s: pose indices not dense 0..%d (index %d at position %d)"
                           % (path, len(poses) - 1, p[0], i))
    return poses


def read_routes(path, town):
    routes = []
    with open(path) as f:
        for row in csv.DictReader(f):
            if row["town"] == town:
                routes.append((int(row["route"]), row["split"],
                               int(row["start_index"]), int(row["goal_index"])))
    routes.sort()
    return routes


# ---------------------------------------------------------------- geometry

def norm_yaw(deg):
    """Normalise to (-180, 180]."""
    y = math.fmod(deg, 360.0)
    if y <= -180.0:
        y += 360.0
    elif y > 180.0:
        y -= 360.0
    return y


def build_town(name, split, src, log):
    world_offset, map_offset, grid_size, edges = read_planner(
        os.path.join(src, name + "_planner.txt"))
    poses_carla = read_spawns(os.path.join(src, name + "_spawn_points.csv"))
    routes = read_routes(os.path.join(src, "nocrash_routes.csv"), name)

    # --- graph
    directed = set()
    for a, b, length, k in edges:
        for p in (a, b):
            if not (0 <= p[0] < grid_size[0] and 0 <= p[1] < grid_size[1]):
                raise MapError("%s planner line %d: node %s outside grid %s" % (name, k, p, grid_size))
        if a == b:
            raise MapError("%s planner line %d: edge from %s to itself" % (name, k, a))
        if a[0] != b[0] and a[1] != b[1]:
            raise MapError("%s planner line %d: edge %s-%s not axis-aligned" % (name, k, a, b))
        if length != abs(a[0] - b[0]) + abs(a[1] - b[1]):
            raise MapError("%s planner line %d: edge %s-%s length %d != grid distance"
                           % (name, k, a, b, length))
        if (a, b) in directed:
            raise MapError("%s planner line %d: duplicate directed edge %s-%s" % (name, k, a, b))
        directed.add((a, b))
    one_way = sorted(e for e in directed if (e[1], e[0]) not in directed)
    grid_nodes = sorted({p for e in directed for p in e})
    node_id = {p: i for i, p in enumerate(grid_nodes)}
    roads = sorted({tuple(sorted((node_id[a], node_id[b]))) for a, b in directed})

    # --- grid to world, right-handed (y negated)
    def grid_x(gx):
        return ((gx + 2) * PX_PER_NODE) * M_PER_PX + map_offset[0] - world_offset[0]

    def grid_y(gy):
        return -(((gy + 2) * PX_PER_NODE) * M_PER_PX + map_offset[1] - world_offset[1])

    cols = sorted({p[0] for p in grid_nodes})
    rows = sorted({p[1] for p in grid_nodes})
    col_grid = {c: grid_x(c) for c in cols}
    row_grid = {r: grid_y(r) for r in rows}

    # roads as segments: ('h', row, gx_lo, gx_hi) or ('v', col, gy_lo, gy_hi)
    segs = []
    for a, b in roads:
        pa, pb = grid_nodes[a], grid_nodes[b]
        if pa[1] == pb[1]:
            segs.append(("h", pa[1], min(pa[0], pb[0]), max(pa[0], pb[0]), (a, b)))
        else:
            segs.append(("v", pa[0], min(pa[1], pb[1]), max(pa[1], pb[1]), (a, b)))

    # --- poses, right-handed
    poses = []
    for idx, x, y, yaw in poses_carla:
        h = norm_yaw(-yaw)
        if abs(h / 90.0 - round(h / 90.0)) > 1e-9:
            raise MapError("%s pose %d: yaw %g is not a multiple of 90" % (name, idx, yaw))
        hr = math.radians(h)
        nx, ny = round(math.sin(hr)), round(-math.cos(hr))  # right normal, exact
        poses.append((idx, x, -y, h, nx, ny))

    def assign(colv, rowv):
        """Pose -> segment index (the road it lies beside), using line values colv/rowv."""
        out = []
        for idx, x, y, h, nx, ny in poses:
            horizontal = ny != 0  # normal along y: heading along x
            best = None
            for si, (kind, line, lo, hi, _) in enumerate(segs):
                if kind != ("h" if horizontal else "v"):
                    continue
                if horizontal:
                    e0, e1 = sorted((colv[lo], colv[hi]))
                    along, perp = x, abs(y - rowv[line])
                else:
                    e0, e1 = sorted((rowv[lo], rowv[hi]))
                    along, perp = y, abs(x - colv[line])
                if not (e0 <= along <= e1):
                    continue
                if best is None or perp < best[0]:
                    best = (perp, si)
            if best is None:
                raise MapError("%s pose %d at (%.2f, %.2f) heading %g: lies beside no road"
                               % (name, idx, x, y, h))
            out.append(best[1])
        return out

    owner = assign(col_grid, row_grid)

    # --- fit one coordinate per grid line
    est = {("x", c): [] for c in cols}
    est.update({("y", r): [] for r in rows})
    for (idx, x, y, h, nx, ny), si in zip(poses, owner):
        kind, line = segs[si][0], segs[si][1]
        if kind == "h":
            est[("y", line)].append(y - LANE_OFFSET * ny)
        else:
            est[("x", line)].append(x - LANE_OFFSET * nx)
    col_fit = {c: (statistics.mean(est[("x", c)]) if est[("x", c)] else col_grid[c]) for c in cols}
    row_fit = {r: (statistics.mean(est[("y", r)]) if est[("y", r)] else row_grid[r]) for r in rows}

    # the fit must keep the grid's order (else roads would fold over)
    for lines, fit in ((cols, col_fit), (rows, row_fit)):
        vals = [fit[v] for v in lines]
        if lines is rows:
            vals = [-v for v in vals]  # grid y grows downward in CARLA, i.e. -y here
        for u, v, a, b in zip(lines, lines[1:], vals, vals[1:]):
            if not b > a + 2 * JUNCTION_SETBACK:
                raise MapError("%s: fitted grid lines %d and %d too close or out of order"
                               % (name, u, v))

    reassigned = assign(col_fit, row_fit)
    changed = [poses[i][0] for i in range(len(poses)) if reassigned[i] != owner[i]]

    nodes = [(col_fit[p[0]], row_fit[p[1]]) for p in grid_nodes]

    # --- residuals and junction check (fitted geometry)
    res = []
    near_junction = []
    closest = None
    wrong_side = []
    per_line_res = {k: [] for k in est}
    for (idx, x, y, h, nx, ny), si in zip(poses, owner):
        kind, line, lo, hi, (a, b) = segs[si]
        if kind == "h":
            lateral = (y - row_fit[line]) * ny
            ends = (nodes[a][0], nodes[b][0])
            along = x
            key = ("y", line)
        else:
            lateral = (x - col_fit[line]) * nx
            ends = (nodes[a][1], nodes[b][1])
            along = y
            key = ("x", line)
        if lateral <= 0:
            wrong_side.append(idx)
        r = abs(abs(lateral) - LANE_OFFSET)
        res.append((r, idx))
        per_line_res[key].append(r)
        d_end = min(abs(along - e) for e in ends)
        if closest is None or d_end < closest[1]:
            closest = (idx, d_end)
        if d_end < JUNCTION_SETBACK:
            near_junction.append((idx, d_end))

    # --- validation
    degree = [0] * len(nodes)
    for a, b in roads:
        degree[a] += 1
        degree[b] += 1
    for i, d in enumerate(degree):
        if d < 1:
            raise MapError("%s: node %d has no road" % (name, i))
    if len(set(roads)) != len(roads):
        raise MapError("%s: duplicate roads" % name)
    for a, b in roads:
        if not a < b:
            raise MapError("%s: road %d-%d not stored with a < b" % (name, a, b))
        if nodes[a][0] != nodes[b][0] and nodes[a][1] != nodes[b][1]:
            raise MapError("%s: road %d-%d not axis-aligned" % (name, a, b))
    if sorted(node_id.values()) != list(range(len(nodes))):
        raise MapError("%s: node ids not dense" % name)
    if not routes:
        raise MapError("%s: no routes in nocrash_routes.csv" % name)
    for num, sp, s, g in routes:
        if sp != split:
            raise MapError("%s route %d: split %r, expected %r" % (name, num, sp, split))
        for what, v in (("start", s), ("goal", g)):
            if not 0 <= v < len(poses):
                raise MapError("%s route %d: %s index %d not a spawn point (0..%d)"
                               % (name, num, what, v, len(poses) - 1))
    if len({r[0] for r in routes}) != len(routes):
        raise MapError("%s: duplicate route numbers" % name)

    # --- degree classes
    nbrs = [[] for _ in nodes]
    for a, b in roads:
        nbrs[a].append(b)
        nbrs[b].append(a)
    straight, corners, tees, crosses, ends_ = [], [], [], [], []
    for i, nb in enumerate(nbrs):
        if len(nb) == 1:
            ends_.append(i)
        elif len(nb) == 2:
            g0, g1 = grid_nodes[nb[0]], grid_nodes[nb[1]]
            if g0[0] == g1[0] or g0[1] == g1[1]:
                straight.append(i)
            else:
                corners.append(i)
        elif len(nb) == 3:
            tees.append(i)
        else:
            crosses.append(i)

    length = sum(math.hypot(nodes[a][0] - nodes[b][0], nodes[a][1] - nodes[b][1])
                 for a, b in roads)
    grid_length = sum(abs(col_grid[grid_nodes[a][0]] - col_grid[grid_nodes[b][0]]) +
                      abs(row_grid[grid_nodes[a][1]] - row_grid[grid_nodes[b][1]])
                      for a, b in roads)

    # --- report
    log("== %s: %d nodes, %d roads, %d spawn points, %d routes (%s)"
        % (name, len(nodes), len(roads), len(poses), len(routes), split))
    log("   grid %dx%d; nodes: %d T-junctions, %d corners, %d straight degree-2, %d crossings, %d dead ends"
        % (grid_size[0], grid_size[1], len(tees), len(corners), len(straight), len(crosses), len(ends_)))
    if straight:
        log("   straight degree-2 nodes (kept): %s"
            % ", ".join("%d grid %s" % (i, grid_nodes[i]) for i in straight))
    if one_way:
        log("   planner edges without their reverse (taken as two-way): %s" % one_way)
    log("   grid line     grid value   fitted   poses  shift  res.median  res.max")
    for key in [("x", c) for c in cols] + [("y", r) for r in rows]:
        axis, line = key
        gv = col_grid[line] if axis == "x" else row_grid[line]
        fv = col_fit[line] if axis == "x" else row_fit[line]
        rr = per_line_res[key]
        log("   %s %-3d %10s %10s %6d %+6.2f %10s %8s"
            % ("col x" if axis == "x" else "row y", line, fmt(gv), fmt(fv), len(est[key]), fv - gv,
               "%.2f" % statistics.median(rr) if rr else "-", "%.2f" % max(rr) if rr else "-"))
    rs = sorted(res)
    log("   residual |lateral| - %.1f m (distance from lane centre): median %.3f m, max %.3f m (pose %d), "
        "%d poses > %.1f m%s"
        % (LANE_OFFSET, statistics.median([r for r, _ in rs]), rs[-1][0], rs[-1][1],
           sum(1 for r, _ in rs if r > OUTLIER_M), OUTLIER_M,
           (": " + ", ".join("%d (%.2f)" % (i, r) for r, i in rs if r > OUTLIER_M))
           if any(r > OUTLIER_M for r, _ in rs) else ""))
    raw = []
    for (idx, x, y, h, nx, ny), si in zip(poses, owner):
        kind, line = segs[si][0], segs[si][1]
        raw.append(abs(y - row_grid[line]) if kind == "h" else abs(x - col_grid[line]))
    log("   (before the fit: distance from grid centreline %.2f-%.2f m, median %.2f)"
        % (min(raw), max(raw), statistics.median(raw)))
    log("   poses on the left of their heading: %s" % (wrong_side or "none"))
    log("   poses within junction_setback %.1f m of a node along their road: %s"
        % (JUNCTION_SETBACK, ", ".join("%d (%.2f m)" % p for p in near_junction) or "none"))
    log("   closest pose to a node along its road: pose %d, %.2f m" % closest)
    log("   poses assigned to another road after the fit: %s" % (changed or "none"))
    xs = [n[0] for n in nodes]
    ys = [n[1] for n in nodes]
    log("   extent %.2f x %.2f m; centreline length %.1f m (grid values: %.1f m)"
        % (max(xs) - min(xs), max(ys) - min(ys), length, grid_length))

    return {
        "name": name,
        "nodes": nodes,
        "roads": roads,
        "spawn_points": [(x, y, h) for idx, x, y, h, nx, ny in poses],
        "routes": [("nocrash_%s_%02d" % (split, num), split, s, g) for num, sp, s, g in routes],
    }


# ---------------------------------------------------------------- writing

def render(town):
    q = json.dumps
    out = ["{",
           ' "format": %s,' % q(FORMAT),
           ' "version": %d,' % VERSION,
           ' "name": %s,' % q(town["name"]),
           ' "source": %s,' % q(SOURCE),
           ' "frame": %s,' % q(FRAME),
           ' "lane_width": %r,' % LANE_WIDTH,
           ' "lane_offset": %r,' % LANE_OFFSET,
           ' "curb_offset": %r,' % CURB_OFFSET,
           ' "junction_setback": %r,' % JUNCTION_SETBACK]

    def block(key, items, last=False):
        out.append(' "%s": [' % key)
        for i, it in enumerate(items):
            out.append("  " + it + ("," if i + 1 < len(items) else ""))
        out.append(" ]" + ("" if last else ","))

    block("nodes", ["[%s, %s]" % (fmt(x), fmt(y)) for x, y in town["nodes"]])
    block("roads", ["[%d, %d]" % r for r in town["roads"]])
    block("spawn_points", ["[%s, %s, %s]" % (fmt(x), fmt(y), fmt(h))
                           for x, y, h in town["spawn_points"]])
    block("routes", ['{"name": %s, "split": %s, "start": %d, "goal": %d}'
                     % (q(n), q(sp), s, g) for n, sp, s, g in town["routes"]], last=True)
    out.append("}")
    text = "\n".join(out) + "\n"
    json.loads(text)  # must be valid JSON
    return text


def generate(src, out, log):
    written = []
    for name, split in TOWNS:
        town = build_town(name, split, src, log)
        path = os.path.join(out, name + ".json")
        with open(path, "w", newline="\n") as f:
            f.write(render(town))
        written.append(path)
    return written


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--source", default="maps/data/carla",
                    help="folder with the CARLA data (relative to the repository root)")
    ap.add_argument("--out", default="maps/data",
                    help="folder for town01.json, town02.json (relative to the repository root)")
    ap.add_argument("--check", action="store_true",
                    help="regenerate into a temporary folder; exit 1 if --out differs")
    ap.add_argument("--quiet", "-q", action="store_true", help="no fit report")
    args = ap.parse_args(argv)
    src = os.path.join(REPO, args.source)
    out = os.path.join(REPO, args.out)
    log = (lambda s: None) if args.quiet else print

    try:
        if args.check:
            with tempfile.TemporaryDirectory() as tmp:
                fresh = generate(src, tmp, log)
                bad = []
                for p in fresh:
                    committed = os.path.join(out, os.path.basename(p))
                    if not os.path.isfile(committed):
                        bad.append("%s missing" % committed)
                    elif not filecmp.cmp(p, committed, shallow=False):
                        bad.append("%s differs from what scripts/make_maps.py makes" % committed)
            for b in bad:
                print("make_maps --check: " + b, file=sys.stderr)
            if bad:
                print("make_maps --check: FAILED; run scripts/make_maps.py to regenerate",
                      file=sys.stderr)
                return 1
            print("make_maps --check: OK (%s)" % ", ".join(os.path.basename(p) for p in fresh))
            return 0
        os.makedirs(out, exist_ok=True)
        for p in generate(src, out, log):
            print("wrote %s" % os.path.relpath(p, os.getcwd()))
        return 0
    except (MapError, OSError, ValueError, KeyError) as e:
        print("make_maps: error: %s" % e, file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
