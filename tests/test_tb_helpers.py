"""Reading TensorBoard event files in tests (the real files, written by SB3's logger)."""

from pathlib import Path


def tensorboard_scalars(folder: str | Path) -> dict[str, list[tuple[int, float]]]:
    """All scalars under ``folder`` (every event file, recursively): tag -> [(step, value)]."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(folder).rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(path))
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            out.setdefault(tag, []).extend((e.step, e.value) for e in acc.Scalars(tag))
    for tag in out:
        out[tag].sort()
    return out
