# The real objects of ../shared/data/real_objects (ShapeNet, ContactDB, Google Scanned Objects,
# 3DNet and YCB-style models; sources, licences and units in that folder's README), declared as
# simulator instances of the airplane, knife and mug tasks (format: useek.sim.scanned).
# Folders are relative to the root given with `useek sim evaluate --scanned ROOT`.
#
# Axes: `up` is the file axis along the category's +y, `front` the one along its +z (airplane:
# toward the tail; knife: the tip is up and the spine front; mug: away from the handle), read off
# each mesh's silhouette and checked by the oracle's episodes (tests/sim/test_real_objects.py).
# Scale: file units to metres at a size that suits the task: airplanes at the procedural ones'
# span (about 0.36 m), knives about 0.22 m long, mugs and cups about 6.5 cm across the body (the
# Panda's fingers open 8 cm and the mug task grasps across the body). Mass: kg at scale 1 (it
# scales with the volume): about 0.15 kg for an airplane, 0.08 kg for a knife, 0.15 kg for a mug.
# Collision: the sources' own convex parts where they ship them, else V-HACD (made once, cached).
# Keypoints: KeypointNet's annotations where the object has them (ids in the mesh's frame), else
# a geometric rule (useek.sim.keypoint_rules). Cups have no handle: `symmetry: y`.
objects:
  # airplanes
  - {name: shapenet_d605a53c, category: airplane, folder: airplane/shapenet_d605a53c, visual: model_normalized.obj, collision: vhacd/model.obj,
     up: +y, front: +z, scale: 0.55, mass: 0.9,
     keypoints: {keypointnet: ../keypointnet/annotations/airplane.json, model_id: d605a53c0917acada80799ffaf21ea7d}}
  - {name: shapenet_886942, category: airplane, folder: airplane/shapenet_886942, visual: model_normalized.obj, collision: vhacd/model.obj,
     up: +y, front: +z, scale: 0.4, mass: 2.3, keypoints: "rule:airplane"}
  - {name: 3dnet_biplane, category: airplane, folder: airplane/3dnet_biplane, visual: ae75f162762b1094305dbf76db62982a.obj, collision: vhacd,
     up: +z, front: +y, scale: 0.36, mass: 3.2, keypoints: "rule:airplane"}
  - {name: 3dnet_fighter_jet, category: airplane, folder: airplane/3dnet_fighter_jet, visual: b356ef92a2052648b8494b55ada518dc.obj, collision: vhacd,
     up: +z, front: +y, scale: 0.4, mass: 2.3, keypoints: "rule:airplane"}
  - {name: contactdb_airplane, category: airplane, folder: airplane/contactdb_airplane, visual: airplane.stl,
     collision: [contact0.stl, contact1.stl, contact2.stl, contact3.stl, contact4.stl, contact5.stl, contact6.stl, contact7.stl],
     up: +z, front: -y, scale: 2.0, mass: 0.02, keypoints: "rule:airplane"}
  # knives
  - {name: contactdb_knife, category: knife, folder: knife/contactdb_knife, visual: knife.stl, collision: [contact0.stl, contact1.stl],
     up: +y, front: -x, scale: 1.0, mass: 0.08, keypoints: "rule:knife"}
  - {name: utensil_knife_blue, category: knife, folder: knife/utensil_knife_blue, visual: textured.obj, collision: collision.obj,
     up: +x, front: +y, scale: 1.0, mass: 0.08, keypoints: "rule:knife"}
  - {name: 3dnet_butter_knife, category: knife, folder: knife/3dnet_butter_knife, visual: a222025ed55fedce05fed36dd00291a.obj, collision: vhacd,
     up: +z, front: +x, scale: 0.22, mass: 7.5, keypoints: "rule:knife"}
  # mugs
  - {name: shapenet_1d18255a, category: mug, folder: mug/shapenet_1d18255a, visual: model_normalized.obj, collision: vhacd/model.obj,
     up: +y, front: +z, scale: 0.13, mass: 68.0,
     keypoints: {keypointnet: ../keypointnet/annotations/mug.json, model_id: 1d18255a04d22794e521eeb8bb14c5b3}}
  - {name: shapenet_3143a4ac, category: mug, folder: mug/shapenet_3143a4ac, visual: model_normalized.obj, collision: vhacd/model.obj,
     up: +y, front: +z, scale: 0.135, mass: 61.0,
     keypoints: {keypointnet: ../keypointnet/annotations/mug.json, model_id: 3143a4accdc23349cac584186c95ce9b}}
  - {name: shapenet_c39fb750, category: mug, folder: mug/shapenet_c39fb750, visual: model_normalized.obj, collision: vhacd/model.obj,
     up: +y, front: +z, scale: 0.115, mass: 98.0,
     keypoints: {keypointnet: ../keypointnet/annotations/mug.json, model_id: c39fb75015184c2a0c7f097b1a1f7a5}}
  - {name: 3dnet_mug, category: mug, folder: mug/3dnet_mug, visual: 5c48d471200d2bf16e8a121e6886e18d.obj, collision: vhacd,
     up: +z, front: -x, scale: 0.095, mass: 175.0, keypoints: "rule:mug"}
  - {name: contactdb_mug, category: mug, folder: mug/contactdb_mug, visual: mug.stl,
     collision: [contact0.stl, contact1.stl, contact2.stl, contact3.stl, contact4.stl, contact5.stl, contact6.stl, contact7.stl, contact8.stl,
                 contact9.stl, contact10.stl, contact11.stl, contact12.stl, contact13.stl],
     up: +z, front: -x, scale: 0.8, mass: 0.3, keypoints: "rule:mug"}
  - {name: gso_cole_hardware_mug, category: mug, folder: mug/gso_cole_hardware_mug, visual: model_0.obj, collision: vhacd,
     up: +z, front: -x, scale: 0.52, mass: 1.1, keypoints: "rule:mug"}
  - {name: utensil_mug_blue, category: mug, folder: mug/utensil_mug_blue, visual: textured.obj, collision: vhacd,
     up: +z, front: +x, scale: 0.7, mass: 0.45, keypoints: "rule:mug"}
  # cups (no handle)
  - {name: contactdb_cup, category: mug, folder: mug/contactdb_cup, visual: cup.stl,
     collision: [contact0.stl, contact1.stl, contact2.stl, contact3.stl, contact4.stl, contact5.stl, contact6.stl, contact7.stl, contact8.stl,
                 contact9.stl, contact10.stl, contact11.stl],
     up: +z, front: +x, scale: 0.76, mass: 0.35, keypoints: "rule:cup", symmetry: y}
  - {name: gso_ecoforms_cup, category: mug, folder: mug/gso_ecoforms_cup, visual: model_0.obj,
     collision: [model_collision_0.obj, model_collision_1.obj, model_collision_2.obj],
     up: +z, front: +x, scale: 0.65, mass: 0.55, keypoints: "rule:cup", symmetry: y}
  - {name: bulletarm_cup, category: mug, folder: mug/bulletarm_cup, visual: textured-0008192.obj, collision: vhacd,
     up: +z, front: +x, scale: 0.7, mass: 0.45, keypoints: "rule:cup", symmetry: y}
