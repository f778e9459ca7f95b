# No chain of thought: samples carry no `cot` and the model gets no CoT tokens or loss.
enabled: false
