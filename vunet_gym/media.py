"""Writing frames to MP4 (OpenCV, no extra codecs needed), GIF (Pillow, which imageio
installs) and PNG strips."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from PIL import Image

from vunet_gym.files import atomic_path


def write_mp4(path: str, frames: Sequence[np.ndarray], fps: float = 3.0) -> str:
    """Write uint8 RGB frames (all the same (H, W, 3)) as an MP4 (mp4v), atomically."""
    if not frames:
        raise ValueError("write_mp4 needs at least one frame")
    h, w = frames[0].shape[:2]
    with atomic_path(path) as tmp:
        writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
        if not writer.isOpened():
            raise RuntimeError(f"OpenCV could not open a video writer for {path}")
        for frame in frames:
            writer.write(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR))
        writer.release()
    return path


def write_gif(path: str, frames: Sequence[np.ndarray], fps: float = 3.0,
              colours: int = 256) -> str:
    """Write uint8 RGB frames (all the same (H, W, 3)) as a looping GIF at ``fps`` frames/s,
    atomically; each frame gets its own adaptive palette of ``colours`` (2-256, fewer = a
    smaller file), without dithering."""
    if not frames:
        raise ValueError("write_gif needs at least one frame")
    if not 2 <= colours <= 256:
        raise ValueError(f"colours must be in 2..256, got {colours}")
    images = [Image.fromarray(np.ascontiguousarray(f)).quantize(colours, dither=Image.Dither.NONE)
              for f in frames]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=round(1000 / fps), loop=0)
    return path


def write_png(path: str, image: np.ndarray) -> str:
    """Write a uint8 RGB image as PNG, atomically."""
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(np.ascontiguousarray(image),
                                                  cv2.COLOR_RGB2BGR)):
            raise RuntimeError(f"OpenCV could not write {path}")
    return path


def strip(images: Sequence[np.ndarray], columns: int, labels: Sequence[str] = ()) -> np.ndarray:
    """Tile equally sized uint8 RGB images into a grid, ``columns`` wide, with optional labels."""
    h, w = images[0].shape[:2]
    rows = -(-len(images) // columns)
    out = np.full((rows * (h + 16), columns * w, 3), 255, np.uint8)
    for i, img in enumerate(images):
        r, c = divmod(i, columns)
        out[r * (h + 16):r * (h + 16) + h, c * w:(c + 1) * w] = img
        if i < len(labels):
            cv2.putText(out, labels[i], (c * w + 2, r * (h + 16) + h + 12),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def write_figure(path: str, fig, dpi: int = 110) -> str:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path
