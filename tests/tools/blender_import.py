# Imports each BVH given after "--" with Blender's importer at its default options and prints
# "IMPORT <path> <bones> <first frame> <last frame>" per file. Run by blender_import_test.cpp.
import sys
import builtins

import bpy

# Debian's Blender 3.4 runs Python 3.11, which no longer accepts the importer's open(..., 'rU').
_open = builtins.open
builtins.open = lambda f, mode="r", *a, **k: _open(f, mode.replace("U", ""), *a, **k)

for path in sys.argv[sys.argv.index("--") + 1:]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_anim.bvh(filepath=path)
    obj = bpy.context.selected_objects[0]
    start, end = obj.animation_data.action.frame_range[:]
    print("IMPORT", path, result.pop(), len(obj.data.bones), int(start), int(end), flush=True)
