# @package _global_
# The laptop recipe (the default): conf/train.yaml and its groups as they are. The other
# size: size=demo (make demo, about 6 minutes here). No smoke or paper size yet.
