"""Drake: the UR5 model, the rod plant, the scene, the servo LeafSystems, the closed loop."""
