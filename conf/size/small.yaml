# @package _global_
# The laptop recipe (the default): conf/train.yaml and its groups as they are. The other
# sizes: size=demo (make demo, about 10 minutes here), size=smoke (a few steps, the tests).
