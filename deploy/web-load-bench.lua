-- wrk pacing for deploy/web-load-bench.sh: each connection waits 1 ms between requests, so
-- two connections offer on the order of 1500 requests/s instead of all the CPU wrk can take.
function delay()
  return 1
end
