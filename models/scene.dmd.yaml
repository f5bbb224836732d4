# Model directives of the static scene. The world frame is the UR5 base frame (z up,
# table top at z = 0). The clamp is welded by the scene builder at rod.clamp_position.
directives:
- add_model:
    name: ur5
    file: package://drake_rodservo/ur5/ur5.sdf
- add_weld:
    parent: world
    child: ur5::base_link
- add_model:
    name: table
    file: package://drake_rodservo/table.sdf
- add_weld:
    parent: world
    child: table::table_top
- add_model:
    name: clamp
    file: package://drake_rodservo/clamp.sdf
