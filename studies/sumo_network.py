"""The corridor as a SUMO network: plain XML nodes, edges and connections, built by `netconvert`.

One edge per link (`L<i>`), an acceleration-lane edge `L<i>_acc` where an on-ramp joins, a
one-lane edge per off-ramp, and dedicated platooning lanes as lane permissions (the choices:
`studies.sumo_export`); `route_edges` gives the edges of an origin-destination route.
"""

from __future__ import annotations

import subprocess
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from platoon.engine import SimConfig
from platoon.road.corridor import Corridor
from studies.sumo_tools import CAV_VCLASS, SumoTools, platoons

OFF_RAMP_LENGTH_M = 100.0  #: the off-ramp edge (vehicles arrive on entering it)
LANE_WIDTH_M = 3.2  #: netconvert's default lane width


@dataclass(frozen=True)
class _Edge:
    id: str
    link: int
    from_node: str
    to_node: str
    length_m: float
    lanes: int
    offset: int  #: SUMO lane index of main lane 0 (1 on an acceleration-lane edge)


def _main_edges(c: Corridor) -> list[_Edge]:
    """The main-line edges in driving order."""
    on = {r.link: r for r in c.on_ramps}
    edges: list[_Edge] = []
    for i, length in enumerate(c.link_lengths_m):
        if i in on:
            acc = on[i].length_m
            end_node = f"n{i + 1}" if acc >= length else f"n{i}_acc"
            edges.append(_Edge(f"L{i}_acc", i, f"n{i}", end_node, acc, c.lanes + 1, 1))
            if acc < length:
                edges.append(_Edge(f"L{i}", i, end_node, f"n{i + 1}", length - acc, c.lanes, 0))
        else:
            edges.append(_Edge(f"L{i}", i, f"n{i}", f"n{i + 1}", length, c.lanes, 0))
    return edges


def fmt_number(x: float) -> str:
    """A number as written into SUMO's XML (6 significant digits)."""
    return f"{x:.6g}"


def _ramp_shape(x_m: float, lanes: int) -> str:
    """An off-ramp's geometry: from the main road's right edge at the diverge, slanting away
    (the lanes spread to the right of an edge's geometry, 3.2 m each)."""
    y0 = -LANE_WIDTH_M * lanes
    pts = ((x_m, y0), (x_m + OFF_RAMP_LENGTH_M, y0 - 0.1 * OFF_RAMP_LENGTH_M))
    return " ".join(f"{fmt_number(x)},{fmt_number(y)}" for x, y in pts)


def write_xml(root: ET.Element, path: Path) -> None:
    """`root` indented, with an XML declaration, to `path`."""
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


def write_network(config: SimConfig, out_dir: Path, tools: SumoTools) -> Path:
    """Plain XML (nodes, edges, connections) and the netconvert-built `corridor.net.xml`."""
    c = config.corridor
    v_f = config.model.road.free_speed_mps
    edges = _main_edges(c)
    platoon_lanes = set(config.policy.platooning_lanes(c.lanes))
    restrict = (
        platoons(config)
        and config.lane_change.dedicated
        and platoon_lanes
        and len(platoon_lanes) < c.lanes
    )
    must_use_right = {r.link for r in c.on_ramps} | {o.link for o in c.off_ramps}

    nodes = ET.Element("nodes")
    xs = {f"n{i}": float(x) for i, x in enumerate(c.link_starts_m)}
    xs[f"n{len(c.link_lengths_m)}"] = c.length_m
    for r in c.on_ramps:
        xs[f"n{r.link}_acc"] = float(c.link_starts_m[r.link]) + r.length_m
    for name, x in sorted(xs.items(), key=lambda kv: kv[1]):
        if name.endswith("_acc") and x >= float(c.link_ends_m[int(name[1:-4])]):
            continue
        ET.SubElement(nodes, "node", id=name, x=fmt_number(x), y="0", type="priority")
    for o in c.off_ramps:
        x = float(c.link_ends_m[o.link])
        end = _ramp_shape(x, c.lanes).split()[-1].split(",")
        ET.SubElement(nodes, "node", id=f"{o.name}_end", x=end[0], y=end[1], type="priority")

    edge_root = ET.Element("edges")
    for e in edges:
        el = ET.SubElement(
            edge_root,
            "edge",
            id=e.id,
            attrib={"from": e.from_node, "to": e.to_node},
            numLanes=str(e.lanes),
            speed=fmt_number(v_f),
            length=fmt_number(e.length_m),
            priority="2",
        )
        for lane in range(e.lanes):
            main = lane - e.offset  # -1: the acceleration lane
            attrs = {"index": str(lane)}
            if (
                restrict
                and main >= 0
                and main not in platoon_lanes
                and e.link not in must_use_right
            ):
                attrs["disallow"] = CAV_VCLASS
            if len(attrs) > 1:
                ET.SubElement(el, "lane", attrs)
    for o in c.off_ramps:
        ET.SubElement(
            edge_root,
            "edge",
            id=o.name,
            attrib={"from": f"n{o.link + 1}", "to": f"{o.name}_end"},
            numLanes="1",
            speed=fmt_number(v_f),
            priority="1",
            length=fmt_number(OFF_RAMP_LENGTH_M),
            shape=_ramp_shape(float(c.link_ends_m[o.link]), c.lanes),
        )

    con = ET.Element("connections")
    for a, b in zip(edges, edges[1:], strict=False):
        for k in range(c.lanes):
            ET.SubElement(
                con,
                "connection",
                attrib={"from": a.id, "to": b.id},
                fromLane=str(k + a.offset),
                toLane=str(k + b.offset),
            )
    last_of_link = {e.link: e for e in edges}
    for o in c.off_ramps:
        a = last_of_link[o.link]
        ET.SubElement(
            con,
            "connection",
            attrib={"from": a.id, "to": o.name},
            fromLane=str(a.offset),
            toLane="0",
        )

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {k: out_dir / f"corridor.{k}.xml" for k in ("nod", "edg", "con")}
    write_xml(nodes, paths["nod"])
    write_xml(edge_root, paths["edg"])
    write_xml(con, paths["con"])
    net = out_dir / "corridor.net.xml"
    proc = subprocess.run(
        [
            str(tools.netconvert),
            "--node-files",
            str(paths["nod"]),
            "--edge-files",
            str(paths["edg"]),
            "--connection-files",
            str(paths["con"]),
            "--no-turnarounds",
            "true",
            "--no-internal-links",  # a straight road: junction lanes would only add length
            "true",
            "--offset.disable-normalization",
            "true",
            "--output-file",
            str(net),
            "--no-warnings",
            "false",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    (out_dir / "netconvert.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    if proc.returncode != 0 or not net.is_file():
        raise RuntimeError(f"netconvert failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
    return net


def route_edges(c: Corridor, origin: int, destination: int) -> list[str]:
    """The SUMO edges from origin index to destination index (as in `Corridor`)."""
    edges = _main_edges(c)
    first_link = 0 if origin == 0 else c.on_ramps[origin - 1].link
    if destination == len(c.off_ramps):
        last_link, tail = len(c.link_lengths_m) - 1, []
    else:
        off = c.off_ramps[destination]
        last_link, tail = off.link, [off.name]
    return [e.id for e in edges if first_link <= e.link <= last_link] + tail
