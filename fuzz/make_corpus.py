#!/usr/bin/env python3
"""Writes the seed corpus of every fuzz target (fuzz/corpus/<target>/) from the committed test
data (tests/data), standard library only. Small on purpose (a few hundred bytes to a few KB per
seed, under 150 KB in all): libFuzzer mutates small inputs fastest, and every format feature
(binary and text bodies, both byte orders, normals, colours, faces, compression) is in a seed.
The last seeds of some targets are inputs that must be rejected (a misaligned ASCII PLY, CR
line endings, a non-rigid ground truth): error paths are fuzzed too.

Run from the repository root: python3 fuzz/make_corpus.py
"""

import json
import shutil
import struct
import subprocess
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
OUT = ROOT / "fuzz" / "corpus"


def demo_points(n):
    """The first `n` points of tests/data/demo/cloud_bin_0.ply (binary little-endian x y z)."""
    raw = (DATA / "demo" / "cloud_bin_0.ply").read_bytes()
    body = raw[raw.index(b"end_header\n") + len(b"end_header\n"):]
    return [struct.unpack_from("<3f", body, 12 * i) for i in range(n)]


def put(target, name, data):
    d = OUT / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data if isinstance(data, bytes) else data.encode())


def ply_header(fmt, n, props, extra=""):
    lines = ["ply", f"format {fmt} 1.0", "comment seed from tests/data/demo/cloud_bin_0.ply",
             f"element vertex {n}"] + [f"property {t} {p}" for t, p in props]
    return "\n".join(lines) + "\n" + extra + "end_header\n"


def main():
    if OUT.exists():
        shutil.rmtree(OUT)
    pts = demo_points(20)
    xyz = [("float", c) for c in "xyz"]

    # PLY: binary little-endian, ASCII with normals, colours and a face, big-endian doubles.
    put("ply", "binary_le_20.ply", ply_header("binary_little_endian", 20, xyz).encode()
        + b"".join(struct.pack("<3f", *p) for p in pts))
    props = xyz + [("float", "nx"), ("float", "ny"), ("float", "nz"),
                   ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    face = "element face 1\nproperty list uchar int vertex_indices\n"
    body = "".join(f"{x} {y} {z} 0 0 1 {i * 10} 20 30\n" for i, (x, y, z) in enumerate(pts[:6]))
    put("ply", "ascii_normals_colours_face.ply", ply_header("ascii", 6, props, face) + body + "3 0 1 2\n")
    put("ply", "binary_be_double_8.ply", ply_header("binary_big_endian", 8, [("double", c) for c in "xyz"]).encode()
        + b"".join(struct.pack(">3d", *p) for p in pts[:8]))
    # Rejected: one value too many on the second line (issue 14, item 2), CR line endings.
    lines = [f"{x} {y} {z}" for x, y, z in pts[:4]]
    lines[1] += " 7"
    put("ply", "misaligned_ascii.ply", ply_header("ascii", 4, xyz) + "\n".join(lines) + "\n")
    put("ply", "cr_line_endings.ply", ply_header("ascii", 3, xyz).replace("\n", "\r") + "\r".join(lines[2:] + lines[:1]) + "\r")

    # PCD: the header of tests/data/formats/open3d_ascii.pcd with 20 of its points, as ascii and
    # binary; its compressed twin as it is.
    text = (DATA / "formats" / "open3d_ascii.pcd").read_text()
    head, body = text.split("DATA ascii\n", 1)
    rows = body.splitlines()[:20]
    head = head.replace("WIDTH 1187", "WIDTH 20").replace("POINTS 1187", "POINTS 20")
    put("pcd", "ascii_20.pcd", head + "DATA ascii\n" + "\n".join(rows) + "\n")
    packed = b""
    for r in rows:
        v = r.split()
        packed += struct.pack("<6fI", *map(float, v[:6]), int(v[6]))
    put("pcd", "binary_20.pcd", (head + "DATA binary\n").encode() + packed)
    put("pcd", "open3d_compressed.pcd", (DATA / "formats" / "open3d_compressed.pcd").read_bytes())

    # XYZ: the FPFH golden input's first lines (x y z nx ny nz), and a comma/comment variant.
    rows = (DATA / "fpfh_golden" / "input.txt").read_text().splitlines()[:20]
    put("xyz", "six_columns_20.xyz", "\n".join(rows) + "\n")
    put("xyz", "commas_comments.xyz", "# seed\n" + "\n".join(",".join(r.split()[:3]) for r in rows[:5]) + "\n// end\n")
    put("xyz", "cr_line_endings.xyz", "\r".join(" ".join(r.split()[:3]) for r in rows[:5]) + "\r")

    # NPY: (N, 3) float32 little-endian, float64 big-endian Fortran order, version 2.0.
    def npy(descr, fortran, values, n, version=1):
        header = f"{{'descr': '{descr}', 'fortran_order': {fortran}, 'shape': ({n}, 3), }}"
        pre = 10 if version == 1 else 12
        header += " " * ((64 - (pre + len(header) + 1) % 64) % 64) + "\n"
        size = struct.pack("<H" if version == 1 else "<I", len(header))
        return b"\x93NUMPY" + bytes([version, 0]) + size + header.encode() + values
    flat = [c for p in pts[:10] for c in p]
    put("npy", "f4_10x3.npy", npy("<f4", "False", struct.pack(f"<{len(flat)}f", *flat), 10))
    cols = [p[k] for k in range(3) for p in pts[:5]]
    put("npy", "f8_be_fortran_5x3.npy", npy(">f8", "True", struct.pack(f">{len(cols)}d", *cols), 5))
    put("npy", "v2_f4_4x3.npy", npy("<f4", "False", struct.pack("<12f", *flat[:12]), 4, version=2))

    # KITTI: the first 20 records of tests/data/formats/kitti_000000_cut.bin, and one record.
    kitti = (DATA / "formats" / "kitti_000000_cut.bin").read_bytes()
    put("kitti_bin", "records_20.bin", kitti[:320])
    put("kitti_bin", "record_1.bin", kitti[:16])

    # LAS/LAZ: the laspy files as they are (27 KB and 7.6 KB).
    for name in ["laspy_utm.las", "laspy_utm.laz"]:
        put("las", name, (DATA / "formats" / name).read_bytes())

    # Manifests: the demo pairs.tsv, a batch manifest with columns in another order, a
    # sequence.tsv, a gt.log of the demo pair.
    pairs = (DATA / "demo" / "pairs.tsv").read_text()
    put("pairs_tsv", "demo_pairs.tsv", pairs)
    row = pairs.splitlines()[1].split("\t")
    put("pairs_tsv", "batch_columns.tsv", f"source\tname\ttarget\tvoxel_m\n# a comment\n{row[2]}\t{row[0]}\t{row[3]}\t0.05\n")
    put("pairs_tsv", "non_rigid.tsv", pairs.splitlines()[0] + "\n" + "\t".join(row[:7] + ["2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1"]) + "\n")
    put("sequence_tsv", "redkitchen4.tsv", (DATA / "multiway" / "redkitchen4" / "sequence.tsv").read_bytes())
    m = row[7].split()
    matrix = "\n".join(" ".join(m[4 * r:4 * r + 4]) for r in range(4))
    put("gt_log", "demo.log", f"0 1 2\n{matrix}\n")
    put("gt_log", "two_records.log", f"0 1 3\n{matrix}\n1 2 3\n{matrix}\n")

    # Transforms: the demo ground truth and the local-registration start pose.
    put("transform", "demo_gt.txt", (DATA / "demo" / "gt.txt").read_bytes())
    put("transform", "init_5deg_20cm.txt", (DATA / "local_registration" / "init_5deg_20cm.txt").read_bytes())
    put("transform", "one_line.txt", " ".join(m) + "\n")

    # Correspondences: six numbers per line (the demo points against themselves, shifted).
    corr = "".join(f"{x} {y} {z} {x + 0.1} {y} {z}\n" for x, y, z in pts[:10])
    put("correspondences", "shifted_10.txt", corr)
    flat6 = [c for x, y, z in pts[:4] for c in (x, y, z, x, y + 0.2, z)]
    put("correspondences", "f4_4x6.npy", npy("<f4", "False", struct.pack("<24f", *flat6), 4).replace(b"(4, 3)", b"(4, 6)"))

    # Config: every field documented (`dfc config`, as TOML), a preset, and the JSON form.
    dfc = ROOT / "target" / "debug" / "dfc"
    default = subprocess.run([dfc, "config"], check=True, capture_output=True, text=True).stdout
    put("config", "default.toml", default)
    put("config", "outdoor.toml", subprocess.run([dfc, "config", "--preset", "outdoor"], check=True,
                                                  capture_output=True, text=True).stdout)
    put("config", "partial.toml", "[solver]\nnum_seeds = 50\n\n[refine]\nenabled = false\n")
    put("config", "default.json", json.dumps(tomllib.loads(default), indent=1))
    put("config", "partial.json", '{"preprocess": {"voxel_size_m": 0.05}, "model": {"threads": 2}}')

    total = sum(f.stat().st_size for f in OUT.rglob("*") if f.is_file())
    print(f"{sum(1 for f in OUT.rglob('*') if f.is_file())} seeds, {total} bytes")


if __name__ == "__main__":
    main()
