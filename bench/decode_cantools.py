"""What a cantools user writes to get a CSV of chosen signals on the log's time axis
(cantools issue #653): python-can reads the log, cantools decodes, csv writes.

usage: python decode_cantools.py LOG DBC OUT.csv MSG.SIG [MSG.SIG ...]

Same semantics as `canekf decode --layout wide --fill hold`: one row per frame that carries a
chosen signal, each column the last value seen (blank before the first). canekf's tests compare
its output with this script's; bench/decode_throughput.sh times both.
"""
import csv
import sys

import can
import cantools


def main():
    log, dbc, out = sys.argv[1:4]
    specs = [s.split(".", 1) for s in sys.argv[4:]]
    db = cantools.database.load_file(dbc)
    # (frame id, extended) -> (message, [(signal name, column)])
    wanted = {}
    for col, (mname, sname) in enumerate(specs):
        m = db.get_message_by_name(mname)
        key = (m.frame_id, bool(m.is_extended_frame))
        wanted.setdefault(key, (m, []))[1].append((sname, col))
    row = [""] * len(specs)
    with open(out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["t"] + [".".join(s) for s in specs])
        for msg in can.LogReader(log):
            hit = wanted.get((msg.arbitration_id, bool(msg.is_extended_id)))
            if hit is None:
                continue
            m, cols = hit
            try:
                values = m.decode(msg.data, decode_choices=False, allow_truncated=True)
            except Exception:  # noqa: BLE001 - a frame cantools refuses is skipped
                continue
            any_ = False
            for sname, col in cols:
                if sname in values:
                    row[col] = values[sname]
                    any_ = True
            if any_:
                w.writerow(["%.6f" % msg.timestamp] + row)


main()
