blindkit_recipe: 1
# Blind to every vehicle (car, truck, bus, motorcycle) on COCO, on a CPU.
#   blindkit fit --config coco_vehicles_blind
# It is these three fragments, merged in order (the same as three --config flags):
compose: [model/blind_cpu, data/coco_vehicles, trainer/cpu]
