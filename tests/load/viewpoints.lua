-- viewpoints.lua - wrk script for cuboidd: every request asks for a
-- different camera, so no two frames are the same (and no cache helps).
--
-- Environment (all optional): W, H (512), ALGO (cuboid), INTERP (nearest),
-- FORMAT (png), VOLUME (the server's default; "a,b,c": request n asks
-- for the (n mod 3)th, so a balancer that hashes on volume= spreads
-- them), EXTRA (appended to the query, e.g. "tf=ct-bone"), VIEWS: "walk"
-- (default: a golden-angle walk, no view twice), "bench" (cycle through
-- cuboid-bench's 32 --views all directions, so frames/s compares with its
-- offline frame times) or "orbit" (a viewer orbiting at el=20 in az steps
-- of STEP degrees, default 5: every view comes again each lap, as a cache
-- in front sees it).
--
-- done() prints a summary and one machine-readable line:
--   RESULT frames_per_s=.. p50_ms=.. p90_ms=.. p99_ms=.. requests=..
--          non2xx=.. socket_errors=..

local function env(name, default)
  local v = os.getenv(name)
  if v == nil or v == "" then return default end
  return v
end

local base = "/render?w=" .. env("W", "512") .. "&h=" .. env("H", "512") ..
  "&algo=" .. env("ALGO", "cuboid") .. "&interp=" .. env("INTERP", "nearest") ..
  "&format=" .. env("FORMAT", "png")
local volumes = {}
for v in string.gmatch(env("VOLUME", ""), "[^,]+") do table.insert(volumes, v) end
if env("EXTRA", nil) then base = base .. "&" .. env("EXTRA", nil) end

local threads = {}
local thread_id = 0

function setup(thread)
  thread_id = thread_id + 1
  thread:set("tid", thread_id)
  table.insert(threads, thread)
end

local n = 0
function init(args)
  -- Distinct sequences per thread: a golden-angle walk over the sphere.
  n = (tid or 1) * 7919
end

-- cuboid-bench --views all: 26 axis/edge/corner directions + 6 oblique.
local bench_views = {
  {-45,-35.26}, {0,-45}, {45,-35.26}, {-90,-45}, {0,-90}, {90,-45},
  {-135,-35.26}, {180,-45}, {135,-35.26}, {-45,0}, {0,0}, {45,0}, {-90,0},
  {90,0}, {-135,0}, {180,0}, {135,0}, {-45,35.26}, {0,45}, {45,35.26},
  {-90,45}, {0,90}, {90,45}, {-135,35.26}, {180,45}, {135,35.26}, {30,20},
  {75,-15}, {160,40}, {250,-55}, {305,10}, {12,67},
}
local views = env("VIEWS", "walk")
local step = tonumber(env("STEP", "5"))

function request()
  n = n + 1
  local q = base
  if #volumes > 0 then q = q .. "&volume=" .. volumes[n % #volumes + 1] end
  if views == "bench" then
    local v = bench_views[n % #bench_views + 1]
    return wrk.format("GET", string.format("%s&az=%g&el=%g", q, v[1], v[2]))
  end
  if views == "orbit" then
    return wrk.format("GET", string.format("%s&az=%g&el=20", q, (n * step) % 360))
  end
  local az = (n * 137.50776) % 360 - 180
  local el = (n * 23.1) % 150 - 75
  return wrk.format("GET", string.format("%s&az=%.3f&el=%.3f", q, az, el))
end

function done(summary, latency, requests)
  local secs = summary.duration / 1e6
  local e = summary.errors
  local socket = e.connect + e.read + e.write + e.timeout
  local fps = summary.requests / secs
  io.write(string.format("frames/s     %.1f\n", fps))
  io.write(string.format("latency p50  %.1f ms   p90 %.1f ms   p99 %.1f ms   max %.1f ms\n",
    latency:percentile(50) / 1e3, latency:percentile(90) / 1e3,
    latency:percentile(99) / 1e3, latency.max / 1e3))
  io.write(string.format("requests     %d in %.1f s, %.1f MB\n", summary.requests, secs,
    summary.bytes / 1e6))
  io.write(string.format("non-2xx      %d\n", e.status))
  io.write(string.format("socket errs  %d (connect %d, read %d, write %d, timeout %d)\n",
    socket, e.connect, e.read, e.write, e.timeout))
  io.write(string.format("RESULT frames_per_s=%.2f p50_ms=%.2f p90_ms=%.2f p99_ms=%.2f requests=%d non2xx=%d socket_errors=%d\n",
    fps, latency:percentile(50) / 1e3, latency:percentile(90) / 1e3,
    latency:percentile(99) / 1e3, summary.requests, e.status, socket))
end
