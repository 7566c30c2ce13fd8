-- soak.lua - wrk script of tests/load/soak.sh: every request a new camera
-- and a rotating mix of traversals and formats, so a long run exercises
-- every render path and both encoders at once.
--
-- Environment: W, H (512), VOLUME (server default), SEED (offsets the
-- viewpoint walk, so successive segments of a soak see new views),
-- MIX: comma-separated algorithms cycled per request (cuboid,pixel,tiled,
-- cuboid: cuboid order twice as often as each pixel order).
--
-- done() prints one line:
--   RESULT requests=.. frames_per_s=.. p50_ms=.. p99_ms=.. max_ms=..
--          non2xx=.. socket_errors=..

local function env(name, default)
  local v = os.getenv(name)
  if v == nil or v == "" then return default end
  return v
end

local base = "/render?w=" .. env("W", "512") .. "&h=" .. env("H", "512")
if env("VOLUME", nil) then base = base .. "&volume=" .. env("VOLUME", nil) end

local algos = {}
for a in string.gmatch(env("MIX", "cuboid,pixel,tiled,cuboid"), "[^,]+") do
  table.insert(algos, a)
end

local thread_id = 0
function setup(thread)
  thread_id = thread_id + 1
  thread:set("tid", thread_id)
end

local n = 0
function init(args)
  n = (tid or 1) * 7919 + tonumber(env("SEED", "0"))
end

function request()
  n = n + 1
  local az = (n * 137.50776) % 360 - 180
  local el = (n * 23.1) % 150 - 75
  local algo = algos[n % #algos + 1]
  -- Every third frame trilinear, every other one JPEG.
  local interp = (n % 3 == 0) and "linear" or "nearest"
  local fmt = (n % 2 == 0) and "format=jpeg&quality=80" or "format=png"
  return wrk.format("GET", string.format("%s&az=%.3f&el=%.3f&algo=%s&interp=%s&%s",
    base, az, el, algo, interp, fmt))
end

function done(summary, latency, requests)
  local secs = summary.duration / 1e6
  local e = summary.errors
  local socket = e.connect + e.read + e.write + e.timeout
  io.write(string.format("RESULT requests=%d frames_per_s=%.2f p50_ms=%.2f p99_ms=%.2f max_ms=%.2f non2xx=%d socket_errors=%d\n",
    summary.requests, summary.requests / secs, latency:percentile(50) / 1e3,
    latency:percentile(99) / 1e3, latency.max / 1e3, e.status, socket))
end
