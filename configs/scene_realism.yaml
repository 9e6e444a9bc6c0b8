# Domain randomisation of the rendered scenes (issue 16): every setting with its range, in one
# place. Used by scripts/render_dataset.py --scene-config configs/scene_realism.yaml; each
# field is a SceneConfig field (envs/scene_config.py documents it). Off by default; the shipped
# models were trained without these (MuJoCo's built-in table textures, two white lights,
# k-means colour shades of the scanned meshes).
object_texture: true            # the target's scanned vertex colours as a baked UV texture
random_textures: true           # a procedural table texture per scene (noise, grain, tiles, speckle, photo)
texture_size: 256               # pixels
backdrop: true                  # three textured walls 2.2-3.2 m from the table centre, textured floor
extra_lights: [0, 3]            # extra spot lights above the table, besides the key and fill lights
light_colour: 0.3               # each light's RGB x U(0.7, 1.3) per channel
light_diffuse: [0.35, 1.0]      # key light intensity range (grey level before the colour)
light_ambient: [0.1, 0.4]       # ambient intensity range
light_elevation_deg: [20.0, 88.0]
table_tint: [0.3, 1.0]          # each RGB channel of the table's tint (multiplies its texture)
table_texrepeat: [1.0, 8.0]     # texture repetitions over the table top
distractor_models_dir: ../shared/data/lmo/models   # the other LM-O objects join the distractors
max_distractors: 8
