# capture module: see capture/ (issue 4)
