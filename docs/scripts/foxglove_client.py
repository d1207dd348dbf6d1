"""A Foxglove WebSocket client that subscribes to every channel a server
advertises and counts what arrives: what one Foxglove app connected to
`grip view` receives. Used by docs/scripts/view_load.sh.

    python3 foxglove_client.py URL CHANNELS SECONDS

Waits until at least CHANNELS channels are advertised, subscribes to all,
then counts binary message bytes for SECONDS and prints one JSON line.
"""
import json
import sys
import time

from websockets.sync.client import connect


def main() -> None:
    url, want, secs = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    channels = {}
    with connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        deadline = time.monotonic() + 60
        while len(channels) < want:
            if time.monotonic() > deadline:
                sys.exit(f"only {len(channels)} of {want} channels advertised in 60 s")
            frame = ws.recv(timeout=60)
            if isinstance(frame, str):
                op = json.loads(frame)
                if op.get("op") == "advertise":
                    for c in op["channels"]:
                        channels[c["id"]] = c["topic"]
        subs = [{"id": i, "channelId": cid} for i, cid in enumerate(sorted(channels))]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
        start, nbytes, messages = time.monotonic(), 0, 0
        while (left := secs - (time.monotonic() - start)) > 0:
            try:
                frame = ws.recv(timeout=left)
            except TimeoutError:
                break
            if isinstance(frame, bytes) and frame[:1] == b"\x01":
                nbytes += len(frame)
                messages += 1
    print(json.dumps({"channels": len(channels), "bytes_per_s": round(nbytes / secs), "messages_per_s": round(messages / secs)}))


if __name__ == "__main__":
    main()
