"""cartpipe's numerical geometry library: numpy and scipy only, nothing of the engine or the kernels.

One public function per module where that is natural; kernels are thin adapters over it.
"""
