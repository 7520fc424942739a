import sys
import time

import jaxcab.demo as d

sigma, init, out = sys.argv[1], sys.argv[2], sys.argv[3]
d.SIZES["quick"]["sigma"] = sigma
t=time.perf_counter()
d.run_demo(out, size="quick", macro_init=init)
print("WALL", time.perf_counter()-t)
