"""URDF structure check: the arm's kinematic tree, read with the standard library's XML parser.

:func:`check_urdf` says in one line what is wrong with a URDF (not XML, a joint naming a missing
link, several roots, a moving joint without limits, no tool frame) before a rigid-body library
reads it. It lives with the camera-model formats because a traverse manifest names the arm's
URDF beside its camera models and both are checked when the traverse is opened.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from rovertrack.errors import CalibrationError

__all__ = ["MOVING_JOINTS", "check_urdf"]

#: URDF joint types that move (and need limits, except ``continuous``).
MOVING_JOINTS = ("revolute", "continuous", "prismatic")


def check_urdf(text: str, source: str, *, tool_frame: str) -> tuple[str, list[str]]:
    """Check a URDF's structure before Pinocchio reads it.

    Parameters
    ----------
    text : str
        The URDF XML.
    source : str
        Its name in messages (the file path).
    tool_frame : str
        A link or joint name that must exist.

    Returns
    -------
    root : str
        The root link (the arm base).
    joints : list of str
        The moving joints, in file order.

    Raises
    ------
    CalibrationError
        One line naming ``source`` and the element: not XML, no ``<robot>``, a joint without
        parent/child or naming a missing link, several roots, no moving joint, a moving joint
        without ``<limit lower upper>``, no ``tool_frame``.
    """
    try:
        root_el = ET.fromstring(text)
    except ET.ParseError as err:
        msg = f"{source}: not valid XML ({err})"
        raise CalibrationError(msg) from err
    if root_el.tag != "robot":
        msg = f"{source}: expected a <robot> URDF document, got <{root_el.tag}>"
        raise CalibrationError(msg)
    links = [str(e.get("name")) for e in root_el.findall("link")]
    if not links:
        msg = f"{source}: robot: no <link>"
        raise CalibrationError(msg)
    children: set[str] = set()
    moving: list[str] = []
    names = set(links)
    for j in root_el.findall("joint"):
        name = j.get("name")
        key = f"joint {name!r}"
        for tag in ("parent", "child"):
            el = j.find(tag)
            link = None if el is None else el.get("link")
            if link is None:
                msg = f"{source}: {key}: no <{tag} link=...>"
                raise CalibrationError(msg)
            if link not in links:
                msg = f"{source}: {key}: {tag} link {link!r} is not a <link>; links: {links}"
                raise CalibrationError(msg)
            if tag == "child":
                children.add(link)
        names.add(str(name))
        if j.get("type") in MOVING_JOINTS:
            lim = j.find("limit")
            if j.get("type") != "continuous" and (
                lim is None or lim.get("lower") is None or lim.get("upper") is None
            ):
                msg = f"{source}: {key}: a {j.get('type')} joint needs <limit lower upper>"
                raise CalibrationError(msg)
            moving.append(str(name))
    roots = [ln for ln in links if ln not in children]
    if len(roots) != 1:
        msg = (
            f"{source}: expected one root link (a tree), got {roots or 'none'}: "
            "a joint is missing between them"
        )
        raise CalibrationError(msg)
    if not moving:
        msg = f"{source}: no revolute or prismatic joint"
        raise CalibrationError(msg)
    if tool_frame not in names:
        msg = f"{source}: tool_frame {tool_frame!r} is not a link or joint; links: {links}"
        raise CalibrationError(msg)
    return roots[0], moving
