# Where generated things live (all git-ignored). Override with paths.data=/big/disk etc.
root: ${oc.env:DEEPSIGHT_ROOT,.}  # the working directory unless DEEPSIGHT_ROOT is set
data: ${paths.root}/data
clips: ${paths.data}/clips/embedded
cache: ${paths.data}/cache
runs: ${paths.root}/runs
