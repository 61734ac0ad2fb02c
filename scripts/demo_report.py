#!/usr/bin/env python3
"""The demo's report: bandwidth and model completeness over time per viewer (like figures 6-7 of
the SLAMCast paper) as out/bandwidth.csv and out/bandwidth.png, and a summary on stdout.

Input per viewer: the progress CSV of `slamcast-explore --progress-csv` (cumulative bytes and
blocks every 100 ms, with unix_time) and its `--summary-json`.
"""

import argparse
import csv
import json
import os
import sys
import urllib.request


def read_progress(path):
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def metric(address, name, labels=""):
    """Sum of the series `name{labels...}` of a Prometheus text endpoint (None if unreachable)."""
    if not address:
        return None
    try:
        text = urllib.request.urlopen(f"http://{address}/metrics", timeout=5).read().decode()
    except OSError:
        return None
    total = None
    for line in text.splitlines():
        if line.startswith("#") or not line.startswith(name):
            continue
        series, _, value = line.rpartition(" ")
        if series.split("{")[0] != name or (labels and labels not in series):
            continue
        total = (total or 0) + float(value)
    return total


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", required=True)
    p.add_argument("--viewer", action="append", default=[], help="NAME=PROGRESS_CSV,SUMMARY_JSON")
    p.add_argument("--capture", help="BEGIN,END unix times of the capture")
    p.add_argument("--reconstruction-metrics", default="")
    p.add_argument("--model-server-metrics", default="")
    p.add_argument("--source", default="")
    p.add_argument("--capture-summary", default="", help="file with slamcast-capture's summary line")
    p.add_argument("--bin", type=float, default=0.5, help="seconds per bandwidth sample")
    args = p.parse_args()

    viewers = []
    for spec in args.viewer:
        name, _, files = spec.partition("=")
        progress_csv, summary_json = files.split(",")
        with open(summary_json) as f:
            summary = json.load(f)
        viewers.append((name, read_progress(progress_csv), summary))
    capture_begin, capture_end = (float(t) for t in args.capture.split(",")) if args.capture else (None, None)
    starts = [rows[0]["unix_time"] for _, rows, _ in viewers if rows]
    if capture_begin:
        starts.append(capture_begin)
    t0 = min(starts)

    # Completeness is measured against the final model (the model server's at the end, else the
    # largest model any viewer was told of): a disconnected viewer does not learn that the model
    # grew, so its own ratio would stay at 100%.
    final_blocks = metric(args.model_server_metrics, "slamcast_model_server_model_blocks")
    if not final_blocks:
        final_blocks = max([r["model_blocks"] for _, rows, _ in viewers for r in rows] + [1])
    # Bandwidth per bin from the cumulative byte counts.
    table = []
    for name, rows, _ in viewers:
        if not rows:
            continue
        next_t, last = rows[0]["unix_time"], rows[0]
        for row in rows[1:] + [rows[-1]]:
            if row["unix_time"] < next_t + args.bin and row is not rows[-1]:
                continue
            dt = row["unix_time"] - last["unix_time"]
            if dt <= 0:
                continue
            model = row["model_blocks"]
            table.append({
                "time_s": round(row["unix_time"] - t0, 3),
                "viewer": name,
                "bandwidth_bytes_per_s": round((row["bytes_received"] - last["bytes_received"]) / dt),
                "bytes_received": int(row["bytes_received"]),
                "local_blocks": int(row["local_blocks"]),
                "model_blocks": int(model),
                "completeness": round(row["local_blocks"] / final_blocks, 4),
                "model_completeness": round(model / final_blocks, 4),
                "connected": int(row["connected"]),
                "request_rate_hz": row["request_rate_hz"],
                "request_blocks": int(row["request_blocks"]),
            })
            last, next_t = row, row["unix_time"]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "bandwidth.csv"), "w", newline="") as f:
        fields = ["time_s", "viewer", "bandwidth_bytes_per_s", "bytes_received", "local_blocks", "model_blocks",
                  "completeness", "model_completeness", "connected", "request_rate_hz", "request_blocks"]
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(table)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    # The model's own growth, as the first viewer saw it while connected.
    first = [r for r in table if r["viewer"] == viewers[0][0] and r["connected"]] if viewers else []
    bottom.plot([r["time_s"] for r in first], [100 * r["model_completeness"] for r in first], color="grey",
                linestyle=":", label="model at the server")
    for name, rows, _ in viewers:
        points = [r for r in table if r["viewer"] == name]
        t = [r["time_s"] for r in points]
        top.plot(t, [r["bandwidth_bytes_per_s"] / 1e3 for r in points], label=name)
        bottom.plot(t, [100 * r["completeness"] for r in points], label=name)
        # Disconnected spans after the first welcome (the progress CSV's `connected` column).
        spans, since, seen = [], None, False
        for r in rows:
            if r["connected"]:
                seen = True
                if since is not None:
                    spans.append((since, r["unix_time"]))
                    since = None
            elif seen and since is None:
                since = r["unix_time"]
        for i, (a, b) in enumerate(spans):
            for ax in (top, bottom):
                ax.axvspan(a - t0, b - t0, color="grey", alpha=0.2,
                           label=f"{name} disconnected" if ax is top and i == 0 else None)
    if capture_begin:
        for ax in (top, bottom):
            ax.axvline(capture_end - t0, color="black", linestyle="--", linewidth=1,
                       label="capture ends" if ax is top else None)
    top.set_ylabel("bandwidth (kB/s)")
    top.set_title("slamcast demo: per-viewer bandwidth and model completeness")
    top.legend(loc="upper right", fontsize="small")
    bottom.set_ylabel("blocks held (% of the final model)")
    bottom.set_xlabel("time since the capture started (s)")
    bottom.set_ylim(0, 105)
    bottom.legend(loc="lower right", fontsize="small")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "bandwidth.png"), dpi=120)

    # Summary.
    print("slamcast demo summary")
    if args.source:
        print(f"  source: {args.source}")
    received = metric(args.reconstruction_metrics, "slamcast_reconstruction_frames_total", 'state="received"')
    fused = metric(args.reconstruction_metrics, "slamcast_reconstruction_frames_total", 'state="fused"')
    dropped = metric(args.reconstruction_metrics, "slamcast_reconstruction_frames_total", 'state="dropped"')
    if received is not None:
        print(f"  frames: {received:.0f} received, {fused or 0:.0f} fused, {dropped or 0:.0f} dropped")
    if final_blocks:
        print(f"  model: {final_blocks:.0f} MC blocks with surface at the model server")
    if capture_begin:
        print(f"  capture: {capture_end - capture_begin:.1f} s")
    if args.capture_summary and os.path.exists(args.capture_summary):
        with open(args.capture_summary) as f:
            line = f.read().strip()
        if line:
            print(f"  capture summary: {line}")
    for name, rows, s in viewers:
        done = s.get("seconds_to_complete")
        start = rows[0]["unix_time"] if rows else t0
        full = f"{start - t0 + done:.1f} s after the capture started" if done is not None else "never (timed out)"
        after = ""
        if done is not None and capture_end:
            after = f", {start + done - capture_end:.1f} s after it ended"
        print(f"  {name}: {s['local_blocks']} blocks ({s['triangles']} triangles), {s['blocks_received']} blocks "
              f"received in {s['batches']} batches, {s['bytes_received'] / 1e6:.2f} MB, "
              f"{s['connects']} connection(s); full model {full}{after}")
    ok = all(s.get("complete") for _, _, s in viewers)
    same = len({s["local_blocks"] for _, _, s in viewers}) == 1
    print(f"  viewers complete: {'yes' if ok else 'NO'}; same number of blocks: {'yes' if same else 'NO'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
