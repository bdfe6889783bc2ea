"""Writes a small catalogue with h5py alone, following dataset/SCHEMA.md (libver at most v110).

Scene 'plane': a textured, tilted plane with a hole of invalid depth; B = A (synthesized, exact);
samples at 0 and 180 deg. With cx = (W - 1) / 2 and cy = (H - 1) / 2 a 180 deg rotation about the
principal point maps pixel centres onto pixel centres, so the samples are exact without resampling.
"""

import json

import h5py
import numpy as np

W, H = 64, 48
FX = FY = 60.0
CX, CY = (W - 1) / 2, (H - 1) / 2


def frame(seed: int = 3):
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    z = 1.2 + 0.004 * u + 0.002 * v
    xyz = np.stack([(u - CX) * z / FX, (v - CY) * z / FY, z], axis=2).astype(np.float32)
    xyz[20:26, 30:40] = np.nan  # no depth return
    rgb = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
    return xyz, rgb


def rz(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def write_catalogue(path, schema_version=1, drop=None) -> str:
    """drop: an HDF5 path to leave out (to make a broken file). Returns the catalogue_id."""
    K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
    xyz, rgb = frame()
    cid = "0123456789abcdef0123456789abcdef"
    items = {}
    with h5py.File(path, "w", libver=("earliest", "v110")) as f:
        f.attrs.update(
            schema="mdreg.catalogue",
            schema_version=np.int64(schema_version),
            catalogue_id=cid,
            created_utc="2026-12-12T00:00:00Z",
            modified_utc="2026-12-12T00:00:00Z",
            tool_version="h5py test writer",
            conventions="see dataset/SCHEMA.md",
        )
        s = f.create_group("scenes/plane")
        s.attrs.update(b_origin="synthesized", gt="exact", static=np.int64(1), width=np.int64(W), height=np.int64(H))
        items["scenes/plane/intrinsics"] = np.array([FX, FY, CX, CY])
        items["scenes/plane/K"] = K
        items["scenes/plane/T_b_from_a"] = np.eye(4)
        meta = {
            "intrinsics": {"fx": FX, "fy": FY, "cx": CX, "cy": CY},
            "intrinsics_source": "flag",
            "tool": {"name": "h5_catalogue.py"},
        }
        for side in ("A", "B"):
            items[f"scenes/plane/{side}/rgb"] = rgb
            items[f"scenes/plane/{side}/xyz"] = xyz
        for deg in (0.0, 180.0):
            g = f"scenes/plane/samples/rot_{deg:+07.2f}"
            f.create_group(g).attrs.update(rotation_deg=deg, reference_angle_deg=deg, gt="exact")
            T = rz(deg)
            if deg == 0.0:
                sx, sr = xyz, rgb
            else:  # (u, v) -> (W-1-u, H-1-v) and p -> Rz(180) p = (-x, -y, z)
                sx = xyz[::-1, ::-1].copy()
                sx[..., :2] *= -1
                sr = rgb[::-1, ::-1].copy()
            items[f"{g}/xyz"] = sx.astype(np.float32)
            items[f"{g}/rgb"] = sr
            items[f"{g}/image_mask"] = np.ones((H, W), np.uint8)
            items[f"{g}/T_sample_from_a"] = T
            items[f"{g}/H_sample_from_a"] = K @ T[:3, :3] @ np.linalg.inv(K)
        for name, value in items.items():
            if name == drop:
                continue
            if value.ndim == 3 or (value.ndim == 2 and value.dtype == np.uint8):
                chunks = (min(120, value.shape[0]),) + value.shape[1:]
                f.create_dataset(name, data=value, chunks=chunks, shuffle=True, compression="gzip", compression_opts=1)
            else:
                f.create_dataset(name, data=value)
        if drop != "scenes/plane/meta_json":
            f.create_dataset("scenes/plane/meta_json", data=json.dumps(meta), dtype=h5py.string_dtype("utf-8"))
    return cid
