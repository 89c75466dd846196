"""The Blender side of the cycles engine: run as a script in a child process,
``python _blender_job.py JOB.json``, where ``import bpy`` works.

It reads the settings (JSON) and arrays (``.npz``) that ``harness.cycles.export.scene_job``
wrote, builds the scene in an empty Blender file, renders it with Cycles on the CPU and
writes the passes as a multilayer EXR (``output`` in the JSON).  It imports nothing of the
project (it runs in Blender's world: only bpy, numpy and the standard library).

One ray per pixel: 1 sample, no adaptive sampling, no denoising, a Box pixel filter of
Cycles' smallest width (0.01 px, so the camera sample sits within 0.005 px of the pixel
centre), a fixed seed, transparent film (alpha 1 where the ray hit, 0 where it missed) and
no bounces: the Position pass is then the hit of the one ray Cycles traced at that pixel.

Per object: a mesh from the base-mesh arrays (smooth-shaded), a Subdivision Surface
modifier of type Simple with adaptive subdivision in pixel space at ``dicing_rate``, and a
material whose displacement output is a Displacement node (Object space, midlevel 0,
scale 1) fed with the height image (Non-Color, float, Linear lookup, Extend) at the
face-corner UV mapped by ``u_scale``/``u_offset``, along the exact normal attribute
``idm_normal`` (object space, turned to world for the node, which turns it back).  The
surface shader is an emission of ``albedo * ambient`` (the contract's shading of a scene
without lights, so Combined is comparable with the reference's image) and writes the same
height lookup as the AOV ``height``.
"""

import json
import sys

import bpy
import numpy as np


def _node(tree, kind, **props):
    n = tree.nodes.new(kind)
    for k, v in props.items():
        setattr(n, k, v)
    return n


def build_object(scene, k, spec, arrays, dicing_rate):
    verts = arrays[f"o{k}_vertices"]
    faces = arrays[f"o{k}_faces"]
    sizes = arrays[f"o{k}_face_sizes"]
    normals = arrays[f"o{k}_normals"]
    corner_uv = arrays[f"o{k}_corner_uv"]
    tex = arrays[f"o{k}_texture"]

    me = bpy.data.meshes.new(f"mesh{k}")
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    me.loops.add(len(faces))
    me.loops.foreach_set("vertex_index", faces.astype(np.int32))
    me.polygons.add(len(sizes))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32)
    me.polygons.foreach_set("loop_start", starts)
    me.polygons.foreach_set("use_smooth", np.ones(len(sizes), bool))
    uv = me.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", corner_uv.astype(np.float32).ravel())
    att = me.attributes.new("idm_normal", "FLOAT_VECTOR", "POINT")
    att.data.foreach_set("vector", normals.astype(np.float32).ravel())
    me.update(calc_edges=True)
    me.validate(verbose=False)

    ob = bpy.data.objects.new(f"object{k}", me)
    scene.collection.objects.link(ob)
    ob.matrix_world = _matrix(spec["matrix_world"])
    mod = ob.modifiers.new("subdivision", "SUBSURF")
    mod.subdivision_type = "SIMPLE"
    mod.levels = 0
    mod.render_levels = 0
    mod.use_adaptive_subdivision = True
    mod.adaptive_space = "PIXEL"
    mod.adaptive_pixel_size = dicing_rate

    rows, cols = tex.shape
    img = bpy.data.images.new(f"heights{k}", width=cols, height=rows, float_buffer=True, is_data=True)
    img.colorspace_settings.name = "Non-Color"
    rgba = np.zeros((rows, cols, 4), np.float32)
    rgba[..., 0] = rgba[..., 1] = rgba[..., 2] = tex
    rgba[..., 3] = 1.0
    img.pixels.foreach_set(rgba.ravel())           # Blender's first pixel row is the bottom one
    img.pack()

    mat = bpy.data.materials.new(f"material{k}")
    mat.use_nodes = True
    mat.displacement_method = "DISPLACEMENT"
    tree = mat.node_tree
    for n in list(tree.nodes):
        tree.nodes.remove(n)
    out = _node(tree, "ShaderNodeOutputMaterial", target="CYCLES")
    uvn = _node(tree, "ShaderNodeUVMap", uv_map="UVMap")
    sep = _node(tree, "ShaderNodeSeparateXYZ")
    mul = _node(tree, "ShaderNodeMath", operation="MULTIPLY_ADD")
    mul.inputs[1].default_value = spec["u_scale"]
    mul.inputs[2].default_value = spec["u_offset"]
    comb = _node(tree, "ShaderNodeCombineXYZ")
    texn = _node(tree, "ShaderNodeTexImage", image=img, interpolation="Linear", extension="EXTEND")
    attn = _node(tree, "ShaderNodeAttribute", attribute_type="GEOMETRY", attribute_name="idm_normal")
    vt = _node(tree, "ShaderNodeVectorTransform", vector_type="NORMAL", convert_from="OBJECT", convert_to="WORLD")
    disp = _node(tree, "ShaderNodeDisplacement", space="OBJECT")
    disp.inputs["Midlevel"].default_value = 0.0
    disp.inputs["Scale"].default_value = 1.0
    emission = _node(tree, "ShaderNodeEmission")
    emission.inputs["Color"].default_value = list(spec["emission"]) + [1.0]
    emission.inputs["Strength"].default_value = 1.0
    aov = _node(tree, "ShaderNodeOutputAOV")
    aov.aov_name = "height"
    L = tree.links.new
    L(uvn.outputs["UV"], sep.inputs["Vector"])
    L(sep.outputs["X"], mul.inputs[0])
    L(mul.outputs[0], comb.inputs["X"])
    L(sep.outputs["Y"], comb.inputs["Y"])
    L(comb.outputs["Vector"], texn.inputs["Vector"])
    L(texn.outputs["Color"], disp.inputs["Height"])
    L(attn.outputs["Vector"], vt.inputs["Vector"])
    L(vt.outputs["Vector"], disp.inputs["Normal"])
    L(disp.outputs["Displacement"], out.inputs["Displacement"])
    L(emission.outputs["Emission"], out.inputs["Surface"])
    L(texn.outputs["Color"], aov.inputs["Value"])
    me.materials.append(mat)
    return ob


def _matrix(m):
    from mathutils import Matrix

    return Matrix([list(map(float, row)) for row in m])


def main(job_path):
    with open(job_path) as f:
        job = json.load(f)
    arrays = dict(np.load(job["arrays"]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = 1
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 0.01
    cy.seed = int(job.get("seed", 0))
    cy.use_animated_seed = False
    cy.max_bounces = 0
    cy.dicing_rate = 1.0                       # the modifier's pixel size is the rate itself
    cy.max_subdivisions = int(job.get("max_subdivisions", 12))
    scene.render.film_transparent = True
    scene.render.threads_mode = "FIXED"
    scene.render.threads = int(job["threads"])
    scene.render.use_compositing = False
    scene.render.use_sequencer = False
    cam_spec = job["camera"]
    W, H = cam_spec["resolution"]
    scene.render.resolution_x, scene.render.resolution_y = W, H
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
    cam = bpy.data.cameras.new("camera")
    cam.type = "PERSP"
    cam.sensor_fit = "VERTICAL"
    cam.angle_y = cam_spec["fov_y"]
    cam.clip_start = float(job["clip_start"])
    cam.clip_end = float(job["clip_end"])
    cam.shift_x = cam.shift_y = 0.0
    cob = bpy.data.objects.new("camera", cam)
    scene.collection.objects.link(cob)
    cob.matrix_world = _matrix(cam_spec["matrix_world"])
    scene.camera = cob

    for k, spec in enumerate(job["objects"]):
        build_object(scene, k, dict(spec, emission=job["emission"][k]), arrays, job["dicing_rate"])
    # Combined holds the emission as it is: no view transform, look, exposure or gamma
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.world = None

    layer = scene.view_layers[0]
    layer.use_pass_combined = True
    layer.use_pass_z = True
    layer.use_pass_position = True
    layer.use_pass_normal = True
    layer.use_pass_uv = True
    layer.use_pass_object_index = True
    for k in range(len(job["objects"])):
        bpy.data.objects[f"object{k}"].pass_index = k          # IndexOB is the object id
    aov = layer.aovs.add()
    aov.name, aov.type = "height", "VALUE"
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    scene.render.filepath = job["output"]
    bpy.ops.render.render(write_still=True)
    print("idm-harness cycles: wrote", job["output"], flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
