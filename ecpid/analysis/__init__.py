"""Functions of arrays: metrics of one signal, step metrics per segment, summaries over
many runs, linear systems and a plant's linearisation. Nothing here reads a scenario."""
