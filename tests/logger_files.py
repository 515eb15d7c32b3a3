"""Reading back what a logger wrote: W&B offline run files, TensorBoard event files, TorchRL's CSV logger."""
import json


def wandb_history(run_dir):
    """The history rows (``{key: value}``) of every W&B offline run file under ``run_dir``, read from the
    files' record log (a LevelDB-style log of ``wandb_internal_pb2.Record``: 32 KiB blocks, each record
    in chunks behind a 7-byte header ``crc32, length, type``), in order."""
    import struct

    from wandb.proto import wandb_internal_pb2

    rows = []
    for path in sorted(run_dir.rglob("run-*.wandb")):
        data = path.read_bytes()
        assert data[:4] == b":W&B", path
        pos, record = 7, b""  # after the file's header: ":W&B", magic, version
        while pos + 7 <= len(data):
            if 32768 - pos % 32768 < 7:  # a block's tail too short for a header: padding
                pos += 32768 - pos % 32768
                continue
            _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
            if kind == 0:
                break
            record += data[pos + 7:pos + 7 + length]
            pos += 7 + length
            if kind in (1, 4):  # full, or the last chunk of one
                parsed = wandb_internal_pb2.Record.FromString(record)
                if parsed.WhichOneof("record_type") == "history":
                    rows.append({i.key or "/".join(i.nested_key): json.loads(i.value_json)
                                 for i in parsed.history.item})
                record = b""
    return rows


def tensorboard_scalars(run_dir, tag):
    """``{step: value}`` of scalar ``tag`` over every TensorBoard event file under ``run_dir``."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    values = {}
    for path in sorted(run_dir.rglob("events.out.tfevents*")):
        acc = EventAccumulator(str(path))
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            values.update({e.step: e.value for e in acc.Scalars(tag)})
    return values


def csv_scalars(run_dir, tag):
    """``{step: value}`` of scalar ``tag`` from TorchRL's ``CSVLogger`` files (``scalars/<tag>.csv``: rows of
    ``step,value``) under ``run_dir``."""
    values = {}
    for path in sorted(run_dir.rglob(f"scalars/{tag}.csv")):
        for line in path.read_text().split("\n"):
            if line.strip():
                step, value = line.split(",")[:2]
                values[int(float(step))] = float(value)
    return values

