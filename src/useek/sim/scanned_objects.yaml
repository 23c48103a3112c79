# The real scanned mug and cups of ../shared/data/scanned_objects, declared as simulator instances
# of the mug task (format: useek.sim.scanned). The scans are metric, z up; `front` is the file
# axis opposite the handle (the mug frame has its handle toward -z). Folders are relative to the
# root given with `useek sim evaluate --scanned ROOT`.
objects:
  - {name: mug, category: mug, folder: mug, up: +z, front: +x, keypoints: "rule:mug"}
  - {name: blue_cup, category: mug, folder: blue_cup, up: +z, front: -x, keypoints: "rule:mug"}
  - {name: green_cup, category: mug, folder: green_cup, up: +z, front: -x, keypoints: "rule:mug"}
