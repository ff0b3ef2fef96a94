"""The streaming DSP core: octave bands, the lifting db5 DWT, band features, the pipeline.

These modules import nothing else of the project, so the offline model and the online
monitor compute bands with one piece of code.
"""
