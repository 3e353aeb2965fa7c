# colcon stops crawling at a directory that is itself a package, so from this repository's root
# a plain `colcon build` would find radist_ros (package.xml here) but not msg_defs/ (radist_msgs).
# colcon-defaults (part of colcon-common-extensions) reads this file from the directory colcon
# runs in: building with the repository as the workspace then finds both packages.
build:
  base-paths: [".", "msg_defs"]
test:
  base-paths: [".", "msg_defs"]
list:
  base-paths: [".", "msg_defs"]
