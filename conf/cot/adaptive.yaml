# Adaptive chain-of-thought targets (paper Sec. 3.3, App. A): annotate, filter, classify.
# The annotation runs once per frame and is cached; see src/deepsight/cot/pipeline.py.
enabled: true
annotator: scene  # scene: the embedded world's privileged scene_labels | chat: a VLM server
chat:  # an OpenAI-compatible /v1/chat/completions server (the paper used Qwen3-VL-235B)
  url: http://127.0.0.1:8000/v1  # base URL; /chat/completions is appended
  model: Qwen3-VL-235B-A22B-Instruct
  api_key_env: DEEPSIGHT_COT_API_KEY  # the key is read from this variable, never stored; null: no key
  timeout_s: 60
  retries: 3  # extra attempts on timeouts, network errors, HTTP 429 and 5xx
  backoff_s: 2.0  # retry k waits backoff_s * 2**k
  camera: rgb_front
  history_offsets: [20, 10, 5]  # history frames sent with the current one (10 Hz: 2, 1, 0.5 s)
  max_tokens: 400
  temperature: 0.0
filter:
  simple_max_words: 16  # a simple summary is a short decision, not an explanation
  complex_min_words: 5  # a complex summary shorter than this carries no reasoning
max_chars: 256  # cap on a complex summary (the CoT target), cut at a sentence boundary
on_reject: drop  # drop | placeholder: what training does with rejected or failed frames
cache_dir: ${paths.cache}/cot
workers: 1  # parallel annotator calls (threads); raise it for a chat server
history_s: 2.0  # ego speed/yaw history the scene annotator reads the action from
