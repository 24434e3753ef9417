"""Where a compiled program's instructions come from (``bench_main_job.py --hlo``).

XLA's optimized HLO text carries, for each instruction, the Python stack frame it was
traced from (the FileNames / FunctionNames / FileLocations / StackFrames tables at the
top of the module). ``by_source`` counts the instructions per innermost frame, the
function of the model that emitted them, split into those inside fused computations and
the rest (kernels, loops, conditionals and their operands).
"""

from __future__ import annotations

import collections
import os
import re

_TABLES = ("FileNames", "FunctionNames", "FileLocations", "StackFrames")


def _tables(lines):
    out = {name: {} for name in _TABLES}
    table = None
    for line in lines:
        if line in _TABLES:
            table = line
            continue
        m = re.match(r"^(\d+) (.*)$", line)
        if table is None or m is None:
            if line.startswith(("HloModule", "ENTRY", "%")):
                table = None
            continue
        i, rest = int(m.group(1)), m.group(2)
        if table in _TABLES[:2]:
            out[table][i] = rest.strip('"')
        else:
            out[table][i] = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", rest)}
    return out


def by_source(text: str):
    """(Counter of instructions per 'file:function', Counter of the same outside fused
    computations) for one optimized HLO module's text."""
    lines = text.splitlines()
    t = _tables(lines)

    def source(frame_id):
        loc = t["FileLocations"][t["StackFrames"][frame_id]["file_location_id"]]
        path = t["FileNames"][loc["file_name_id"]]
        return f"{os.path.basename(path)}:{t['FunctionNames'][loc['function_name_id']]}"

    every, unfused = collections.Counter(), collections.Counter()
    fused = False
    for line in lines:
        if line and not line.startswith(" ") and line.rstrip().endswith("{"):
            fused = "fused" in line.split()[0] or "fusion" in line.split()[0]
            continue
        m = re.search(r"stack_frame_id=(\d+)", line)
        if m is None or " = " not in line:
            continue
        key = source(int(m.group(1)))
        every[key] += 1
        if not fused:
            unfused[key] += 1
    return every, unfused
