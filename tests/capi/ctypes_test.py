#!/usr/bin/env python3
"""The C API from Python through ctypes, as a Python tool would use libmocha.so: load the shipped
model, characterize a short synthetic walk into every character, check the poses and the errors.
Usage: ctypes_test.py LIBMOCHA.so MODEL.mocha"""
import ctypes as C
import math
import sys


class Options(C.Structure):
    _fields_ = [("struct_size", C.c_uint32), ("character", C.c_char_p), ("method", C.c_int),
                ("seed", C.c_uint64), ("deterministic", C.c_int), ("foot_ik", C.c_int),
                ("smoothing_halflife", C.c_double), ("stream_fps", C.c_double), ("amplitude_gain", C.c_double),
                ("stride_gain", C.c_double), ("style_strength", C.c_double)]


def bind(lib):
    sig = {
        "mocha_version": (C.c_char_p, []),
        "mocha_last_error": (C.c_char_p, []),
        "mocha_model_load": (C.c_void_p, [C.c_char_p]),
        "mocha_model_free": (None, [C.c_void_p]),
        "mocha_model_fps": (C.c_double, [C.c_void_p]),
        "mocha_model_joint_count": (C.c_int, [C.c_void_p]),
        "mocha_model_joint_name": (C.c_char_p, [C.c_void_p, C.c_int]),
        "mocha_model_joint_offset": (C.c_int, [C.c_void_p, C.c_int, C.POINTER(C.c_float)]),
        "mocha_model_character_count": (C.c_int, [C.c_void_p]),
        "mocha_model_character_name": (C.c_char_p, [C.c_void_p, C.c_int]),
        "mocha_options_init": (None, [C.POINTER(Options)]),
        "mocha_characterizer_create": (C.c_void_p, [C.c_void_p, C.POINTER(Options)]),
        "mocha_characterizer_free": (None, [C.c_void_p]),
        "mocha_characterizer_push": (C.c_int, [C.c_void_p, C.POINTER(C.c_float), C.POINTER(C.c_float)]),
        "mocha_characterizer_pose": (C.c_int, [C.c_void_p, C.POINTER(C.c_float), C.POINTER(C.c_float)]),
    }
    for name, (res, args) in sig.items():
        f = getattr(lib, name)
        f.restype, f.argtypes = res, args


def main():
    if len(sys.argv) != 3:
        print(__doc__)
        return 2
    try:
        lib = C.CDLL(sys.argv[1])
    except OSError as e:
        print(f"skipped: cannot load {sys.argv[1]}: {e}")
        return 77
    bind(lib)
    failures = []

    def check(cond, what):
        if not cond:
            failures.append(f"{what} (last error: {lib.mocha_last_error().decode()})")

    check(lib.mocha_model_load(b"/nonexistent.mocha") is None, "a missing model is refused")
    check(b"/nonexistent.mocha" in lib.mocha_last_error(), "the message names the file")
    m = lib.mocha_model_load(sys.argv[2].encode())
    if not m:
        print("cannot load the model:", lib.mocha_last_error().decode())
        return 1
    J = lib.mocha_model_joint_count(m)
    fps = lib.mocha_model_fps(m)
    names = [lib.mocha_model_character_name(m, i).decode() for i in range(lib.mocha_model_character_count(m))]
    check(J > 1 and fps > 0 and len(names) > 0, "joints, rate and characters")
    offsets = (C.c_float * (3 * J))()
    for j in range(J):
        lib.mocha_model_joint_offset(m, j, C.cast(C.byref(offsets, 12 * j), C.POINTER(C.c_float)))
    rot, pos = (C.c_float * (4 * J))(), (C.c_float * (3 * J))()
    out_rot, out_pos = (C.c_float * (4 * J))(), (C.c_float * (3 * J))()
    travel = {}
    for name in names:
        o = Options()
        lib.mocha_options_init(C.byref(o))
        o.character = name.encode()
        c = lib.mocha_characterizer_create(m, C.byref(o))
        check(c is not None, f"a characterizer for {name}")
        if not c:
            continue
        z0 = None
        for f in range(60):
            t = f / fps
            for j in range(J):
                a = 0.25 * math.sin(2 * math.pi * t + 0.3 * j) if j else 0.0
                rot[4 * j:4 * j + 4] = [math.cos(a / 2), math.sin(a / 2), 0.0, 0.0]
                pos[3 * j:3 * j + 3] = offsets[3 * j:3 * j + 3]
            pos[2] = 1.2 * t
            check(lib.mocha_characterizer_push(c, rot, pos) == 0, f"{name}: push frame {f}")
            check(lib.mocha_characterizer_pose(c, out_rot, out_pos) == 0, f"{name}: pose of frame {f}")
            z0 = out_pos[2] if z0 is None else z0
        norms = [sum(out_rot[4 * j + k] ** 2 for k in range(4)) for j in range(J)]
        check(all(abs(n - 1) < 1e-3 for n in norms), f"{name}: unit quaternions")
        check(all(math.isfinite(v) for v in out_pos), f"{name}: finite positions")
        travel[name] = out_pos[2] - z0
        check(0.3 < travel[name] < 3.0, f"{name}: the hips travel with the source ({travel[name]:.2f} m)")
        lib.mocha_characterizer_free(c)
    o = Options()
    lib.mocha_options_init(C.byref(o))
    check(o.style_strength == -1.0, "the style strength's default is -1 (the method's own)")
    check(o.stride_gain == 0.0, "the stride gain's default is 0 (the model's calibration)")
    o.character = b"nobody"
    check(lib.mocha_characterizer_create(m, C.byref(o)) is None, "an unknown character is refused")
    check(names[0].encode() in lib.mocha_last_error(), "the message lists the characters")
    lib.mocha_model_free(m)
    if failures:
        print("\n".join(failures))
        return 1
    print(f"ctypes: {lib.mocha_version().decode()}, {len(names)} characters, hips travel "
          + ", ".join(f"{k} {v:.2f} m" for k, v in travel.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
