# Talos from example-robot-data's talos_reduced.urdf: mass (90.27 kg) and sole rectangle from the model.
name: talos
foot: model      # model: sole measured on the URDF; reference: 0.22 x 0.12 m (docs/thesis-reference.md)
