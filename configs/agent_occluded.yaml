# Episodes of the agent protocol (issue 17): scripts/agent_protocol.py --env-config this file.
# The default episodes (reference 0.45-0.75 m, looking at the mug, few distractors) are nearly
# solved by any sideways move (random moves: 97.5 % success), so nothing is left to learn there.
# These are drawn like the held-out "wild" data (envs.viewpoints): the reference camera
# 0.3-1.3 m away, the object anywhere in the central 80 % of the image, rolled +-15 deg, and
# 4-6 distractors pushed against the target (envs.dataset.occluded_scene_config): which move
# clears the occluder depends on the scene.
object: mug
distance: [0.3, 1.3]
aim_fraction: 0.8
roll_deg: 15.0
scene_config: {min_distractors: 4, max_distractors: 6, distractor_distance_m: [0.0, 0.06]}
