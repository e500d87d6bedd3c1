"""The shortest wall face a LiDAR line detector should trust, from the model's doors.

An open door leaf is a straight segment as long as the door is wide, and a door-width gap
between two wall stubs can be bridged by a line fit; a detector that only trusts segments longer
than the widest door plus a margin cannot mistake either for a wall face. The paper set 1.2 m by
hand; here it is derived per storey (the widest door in the storey; if the storey has none, the
widest in the model; if the model has none, the rules' default).
"""

from __future__ import annotations

from collections import defaultdict

from bimloc.ingest.robotmap.frames import storey_of
from bimloc.ingest.robotmap.rules import Rules


def door_widths(ifc_file: object, unit_scale: float) -> dict[int | None, list[float]]:
    """Door widths in metres by the STEP id of their storey (None: outside any storey)."""
    out: dict[int | None, list[float]] = defaultdict(list)
    for door in ifc_file.by_type("IfcDoor"):
        width = getattr(door, "OverallWidth", None)
        if width is None or width <= 0:
            continue
        storey = storey_of(door)
        out[storey.id() if storey is not None else None].append(float(width) * unit_scale)
    return dict(out)


def min_face_lengths(
    widths: dict[int | None, list[float]], rules: Rules
) -> tuple[dict[int | None, float], float]:
    """(per-storey minimum face length, the model-wide value used where a storey has no doors)."""
    every = [w for ws in widths.values() for w in ws]
    model_value = max(every) + rules.door_margin if every else rules.default_min_face_length
    per = {sid: max(ws) + rules.door_margin for sid, ws in widths.items() if ws}
    return per, model_value
