#include "scal3r/dist/process_group.h"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <fstream>
#include <functional>
#include <cstdlib>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef USE_C10D_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include "scal3r/util/logging.h"

namespace scal3r {
namespace dist {
namespace {

using Clock = std::chrono::steady_clock;
constexpr const char* kPrefix = "scal3r/";
constexpr double kHeartbeatPeriodS = 0.5;
// A rank whose heartbeat has not moved for this long is taken to have stopped.
constexpr double kStalledS = 5.0;

std::chrono::milliseconds Millis(double seconds) {
  return std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000.0));
}


std::vector<uint8_t> Bytes(const std::string& s) { return {s.begin(), s.end()}; }
std::string String(const std::vector<uint8_t>& b) { return {b.begin(), b.end()}; }

bool IsLoopback(const std::string& addr) {
  return addr == "localhost" || addr.rfind("127.", 0) == 0 || addr == "::1";
}

std::string FormatSeconds(double s) {
  std::ostringstream o;
  o << s << " s";
  return o.str();
}

}  // namespace

std::string ErrorMessage(const std::exception& e) {
  if (const auto* c = dynamic_cast<const c10::Error*>(&e)) return c->what_without_backtrace();
  return e.what();
}

std::string ResolveBackend(const DistOptions& o, const torch::Device& device) {
  if (o.backend.empty()) return device.is_cuda() && HaveNccl() ? "nccl" : "gloo";
  SCAL3R_THROW_CHECK(o.backend == "gloo" || o.backend == "nccl")
      << "--dist-backend '" << o.backend << "': expected gloo or nccl";
  SCAL3R_THROW_CHECK(o.backend != "nccl" || HaveNccl())
      << "--dist-backend nccl: this build's libtorch has no NCCL (Debian's libtorch is CPU-only); use gloo";
  SCAL3R_THROW_CHECK(o.backend != "nccl" || device.is_cuda()) << "--dist-backend nccl needs --device cuda";
  return o.backend;
}

struct ProcessGroup::Impl {
  DistOptions options;
  std::string backend;
  torch::Device device{torch::kCPU};
  c10::intrusive_ptr<c10d::Store> tcp;    // the connection (rank 0: also the server)
  c10::intrusive_ptr<c10d::Store> store;  // tcp under kPrefix
  c10::intrusive_ptr<c10d::ProcessGroup> group;
  // The heartbeat: its own store connection, a thread, and how to stop it promptly.
  c10::intrusive_ptr<c10d::Store> beat_store;
  std::thread beat;
  std::mutex beat_mutex;
  std::condition_variable beat_cv;
  bool stop_beat = false;

  ~Impl() {
    {
      std::lock_guard<std::mutex> lock(beat_mutex);
      stop_beat = true;
    }
    beat_cv.notify_all();
    if (beat.joinable()) beat.join();
  }

  std::string Who() const {
    return "rank " + std::to_string(options.rank) + " of " + std::to_string(options.world_size);
  }

  void StartHeartbeat() {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(options.master_port);
    so.isServer = false;
    so.waitWorkers = false;
    so.timeout = Millis(std::min(options.timeout_s, 10.0));
    beat_store = c10::make_intrusive<c10d::PrefixStore>(kPrefix, c10::make_intrusive<c10d::TCPStore>(options.master_addr, so));
    const std::string key = "heartbeat/" + std::to_string(options.rank);
    beat = std::thread([this, key] {
      std::unique_lock<std::mutex> lock(beat_mutex);
      while (!stop_beat) {
        try {
          beat_store->add(key, 1);
        } catch (const std::exception&) {
          // A stall or the store gone (rank 0 ended): the main thread's next call reports the
          // latter; keep beating for the former.
        }
        beat_cv.wait_for(lock, Millis(kHeartbeatPeriodS), [this] { return stop_beat; });
      }
    });
  }

  // What this rank can find out about the others after a failure (a few seconds at most).
  std::string Diagnose() {
    try {
      c10d::TCPStoreOptions so;
      so.port = static_cast<uint16_t>(options.master_port);
      so.waitWorkers = false;
      so.timeout = Millis(std::min(options.timeout_s, 5.0));
      auto s = c10::make_intrusive<c10d::PrefixStore>(kPrefix, c10::make_intrusive<c10d::TCPStore>(options.master_addr, so));
      std::ostringstream why;
      s->set("diagnosed/" + std::to_string(options.rank), std::vector<uint8_t>{1});
      for (int r = 0; r < options.world_size; ++r) {
        const std::string k = "error/" + std::to_string(r);
        if (r != options.rank && s->check({k})) why << "rank " << r << " ended with an error: " << String(s->get(k)) << "; ";
      }
      if (!why.str().empty()) return why.str();
      const auto beats = [&] {
        std::vector<int64_t> b(static_cast<size_t>(options.world_size), -1);
        for (int r = 0; r < options.world_size; ++r) b[static_cast<size_t>(r)] = s->add("heartbeat/" + std::to_string(r), 0);
        return b;
      };
      const std::vector<int64_t> before = beats();
      std::this_thread::sleep_for(Millis(kStalledS * 0.6));
      const std::vector<int64_t> after = beats();
      std::vector<int> stopped, absent;
      for (int r = 0; r < options.world_size; ++r) {
        if (r == options.rank || after[static_cast<size_t>(r)] != before[static_cast<size_t>(r)]) continue;
        (after[static_cast<size_t>(r)] == 0 ? absent : stopped).push_back(r);
      }
      if (stopped.empty() && absent.empty()) {
        return "every rank's heartbeat still runs (a network problem or a rank stuck in a collective?)";
      }
      const auto list = [&](const std::vector<int>& ranks, const char* one, const char* many) {
        for (size_t i = 0; i < ranks.size(); ++i) why << (i ? ", " : "") << "rank " << ranks[i];
        why << (ranks.size() == 1 ? one : many);
      };
      if (!stopped.empty()) list(stopped, " has stopped", " have stopped");
      if (!stopped.empty()) why << " (no heartbeat: died, was killed or stopped)";
      if (!absent.empty()) {
        if (!stopped.empty()) why << "; ";
        list(absent, " never joined", " never joined");
        why << " (not started, or started with another MASTER_ADDR / MASTER_PORT / WORLD_SIZE)";
      }
      return why.str();
    } catch (const std::exception&) {
      return "rank 0's store at " + options.master_addr + ":" + std::to_string(options.master_port) +
             " is gone: rank 0 ended (died, was killed or failed)";
    }
  }

  [[noreturn]] void Fail(const std::string& what, const std::exception& e) {
    const std::string diagnosis = Diagnose();
    throw GroupError(Who() + ": " + what + " failed (" + ErrorMessage(e) + "): " + diagnosis);
  }

  // f(), with a failure turned into Fail(what).
  template <typename F>
  auto Guarded(const std::string& what, F&& f) -> decltype(f()) {
    try {
      return f();
    } catch (const std::exception& e) {
      Fail(what, e);
    }
  }

  // Starts a collective and waits for it.
  void Run(const std::string& what, const std::function<c10::intrusive_ptr<c10d::Work>()>& start) {
    Wait(Guarded(what, start), what);
  }

  void Wait(const c10::intrusive_ptr<c10d::Work>& work, const std::string& what) {
    try {
      work->wait(Millis(options.timeout_s));
    } catch (const std::exception& e) {
      Fail(what, e);
    }
  }

  // Buckets of consecutive tensors of one dtype, at most bucket_bytes each (a larger tensor alone).
  static std::vector<std::vector<torch::Tensor>> Buckets(const std::vector<torch::Tensor>& tensors, int64_t bucket_bytes) {
    std::vector<std::vector<torch::Tensor>> out;
    int64_t bytes = 0;
    for (const torch::Tensor& t : tensors) {
      const int64_t b = t.numel() * static_cast<int64_t>(t.element_size());
      if (out.empty() || bytes + b > bucket_bytes || out.back().front().scalar_type() != t.scalar_type()) {
        out.emplace_back();
        bytes = 0;
      }
      out.back().push_back(t);
      bytes += b;
    }
    return out;
  }
};

ProcessGroup::ProcessGroup(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ProcessGroup::~ProcessGroup() = default;

std::unique_ptr<ProcessGroup> ProcessGroup::Create(const DistOptions& options, const torch::Device& device) {
  SCAL3R_THROW_CHECK(options.Check()) << "invalid distributed options (rank " << options.rank << ", world size "
                                      << options.world_size << ")";
  auto impl = std::make_unique<Impl>();
  impl->options = options;
  // CUDA: this rank's device on its node.
  impl->device = device.is_cuda() && !device.has_index() ? torch::Device(torch::kCUDA, static_cast<int8_t>(options.local_rank))
                                                         : device;
  impl->backend = ResolveBackend(options, device);
  // NCCL enforces the timeout on a dead peer only with asynchronous error handling.
  if (impl->backend == "nccl") ::setenv("NCCL_ASYNC_ERROR_HANDLING", "1", /*overwrite=*/0);
  const std::string where = options.master_addr + ":" + std::to_string(options.master_port);
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<uint16_t>(options.master_port);
    so.isServer = options.rank == 0;
    so.numWorkers = static_cast<size_t>(options.world_size);
    // The ranks meet when the process group connects (bounded by the timeout); the server's own
    // wait for workers would add a second full timeout before that.
    so.waitWorkers = false;
    so.timeout = Millis(options.timeout_s);
    impl->tcp = c10::make_intrusive<c10d::TCPStore>(options.master_addr, so);
    impl->store = c10::make_intrusive<c10d::PrefixStore>(kPrefix, impl->tcp);
  } catch (const std::exception& e) {
    throw GroupError(impl->Who() + ": rendezvous at " + where + " failed within " + FormatSeconds(options.timeout_s) +
                     " (" + ErrorMessage(e) + "): are all " + std::to_string(options.world_size) +
                     " ranks started with the same MASTER_ADDR / MASTER_PORT, and is the port free on rank 0?");
  }
  impl->StartHeartbeat();
  try {
    if (impl->backend == "gloo") {
#ifdef USE_C10D_GLOO
      auto go = c10d::ProcessGroupGloo::Options::create(Millis(options.timeout_s));
      if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME"); ifname != nullptr && *ifname != '\0') {
        go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
      } else if (IsLoopback(options.master_addr)) {
        go->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
      } else {
        go->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      }
      go->threads = 2;
      impl->group = c10::make_intrusive<c10d::ProcessGroupGloo>(
          c10::make_intrusive<c10d::PrefixStore>("scal3r-gloo/", impl->tcp), options.rank, options.world_size, go);
#else
      SCAL3R_THROW() << "this build has no Gloo (libgloo-dev was missing at configure time)";
#endif
    } else {
#ifdef USE_C10D_NCCL
      SCAL3R_THROW_CHECK(device.is_cuda()) << "--dist-backend nccl needs --device cuda";
      auto no = c10d::ProcessGroupNCCL::Options::create();
      no->timeout = Millis(options.timeout_s);
      impl->group = c10::make_intrusive<c10d::ProcessGroupNCCL>(
          c10::make_intrusive<c10d::PrefixStore>("scal3r-nccl/", impl->tcp), options.rank, options.world_size, no);
#else
      SCAL3R_THROW() << "this build has no NCCL";
#endif
    }
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    // The ranks connect to each other here, through the store: a missing rank shows up now.
    const std::string diagnosis = impl->Diagnose();
    throw GroupError(impl->Who() + ": rendezvous at " + where + " failed within " + FormatSeconds(options.timeout_s) +
                     " (" + ErrorMessage(e) + " while connecting the " + impl->backend + " process group): " + diagnosis);
  }
  spdlog::info("{}: {} process group via {}", impl->Who(), impl->backend, where);
  return std::unique_ptr<ProcessGroup>(new ProcessGroup(std::move(impl)));
}

int ProcessGroup::rank() const { return impl_->options.rank; }
int ProcessGroup::world_size() const { return impl_->options.world_size; }
const std::string& ProcessGroup::backend() const { return impl_->backend; }
const DistOptions& ProcessGroup::options() const { return impl_->options; }

void ProcessGroup::Broadcast(const std::vector<torch::Tensor>& tensors, int root, int64_t bucket_bytes) {
  torch::NoGradGuard no_grad;
  for (const auto& bucket : Impl::Buckets(tensors, bucket_bytes)) {
    std::vector<torch::Tensor> flat{torch::cat([&] {
      std::vector<torch::Tensor> parts;
      for (const torch::Tensor& t : bucket) parts.push_back(t.detach().reshape({-1}));
      return parts;
    }())};
    c10d::BroadcastOptions bo;
    bo.rootRank = root;
    bo.timeout = Millis(impl_->options.timeout_s);
    impl_->Run("broadcast", [&] { return impl_->group->broadcast(flat, bo); });
    int64_t offset = 0;
    for (const torch::Tensor& t : bucket) {
      t.detach().copy_(flat[0].narrow(0, offset, t.numel()).view_as(t));
      offset += t.numel();
    }
  }
}

double ProcessGroup::AllReduceMean(const std::vector<torch::Tensor>& tensors, int64_t bucket_bytes) {
  torch::NoGradGuard no_grad;
  const auto start = Clock::now();
  const double scale = 1.0 / static_cast<double>(world_size());
  for (const auto& bucket : Impl::Buckets(tensors, bucket_bytes)) {
    std::vector<torch::Tensor> parts;
    for (const torch::Tensor& t : bucket) parts.push_back(t.reshape({-1}));
    std::vector<torch::Tensor> flat{torch::cat(parts)};
    c10d::AllreduceOptions ao;
    ao.timeout = Millis(impl_->options.timeout_s);
    impl_->Run("all-reduce", [&] { return impl_->group->allreduce(flat, ao); });
    flat[0].mul_(scale);
    int64_t offset = 0;
    for (const torch::Tensor& t : bucket) {
      t.copy_(flat[0].narrow(0, offset, t.numel()).view_as(t));
      offset += t.numel();
    }
  }
  return std::chrono::duration<double>(Clock::now() - start).count();
}

void ProcessGroup::AllReduceSum(const torch::Tensor& tensor) {
  std::vector<torch::Tensor> t{tensor};
  c10d::AllreduceOptions ao;
  ao.timeout = Millis(impl_->options.timeout_s);
  impl_->Run("all-reduce", [&] { return impl_->group->allreduce(t, ao); });
}

void ProcessGroup::Barrier() {
  c10d::BarrierOptions bo;
  bo.timeout = Millis(impl_->options.timeout_s);
  impl_->Run("barrier", [&] { return impl_->group->barrier(bo); });
}

std::vector<uint8_t> ProcessGroup::BroadcastBytes(const std::vector<uint8_t>& bytes, int root) {
  const auto opts = torch::TensorOptions().device(impl_->device);
  torch::Tensor size = torch::full({1}, rank() == root ? static_cast<int64_t>(bytes.size()) : int64_t{0},
                                   opts.dtype(torch::kInt64));
  Broadcast({size}, root);
  const int64_t n = size.cpu().item<int64_t>();
  torch::Tensor data = torch::zeros({std::max<int64_t>(n, 1)}, opts.dtype(torch::kUInt8));
  if (rank() == root && n > 0) {
    data.copy_(torch::from_blob(const_cast<uint8_t*>(bytes.data()), {n}, torch::kUInt8).to(impl_->device));
  }
  Broadcast({data}, root);
  const torch::Tensor host = data.cpu().contiguous();
  return {host.data_ptr<uint8_t>(), host.data_ptr<uint8_t>() + n};
}

void ProcessGroup::BroadcastFile(const std::filesystem::path& path, const std::filesystem::path& copy, int root,
                                 int64_t chunk_bytes) {
  const auto int64 = torch::TensorOptions().dtype(torch::kInt64).device(impl_->device);
  std::ifstream in;
  torch::Tensor size = torch::zeros({1}, int64);
  if (rank() == root) {
    in.open(path, std::ios::binary);
    SCAL3R_THROW_CHECK(in.good()) << path.string() << ": cannot read";
    size.fill_(static_cast<int64_t>(std::filesystem::file_size(path)));
  }
  Broadcast({size}, root);
  const int64_t n = size.cpu().item<int64_t>();
  std::ofstream out;
  const std::filesystem::path partial = copy.string() + ".partial";
  if (rank() != root) {
    out.open(partial, std::ios::binary | std::ios::trunc);
    SCAL3R_THROW_CHECK(out.good()) << partial.string() << ": cannot write";
  }
  torch::Tensor host = torch::empty({std::min(n, chunk_bytes)}, torch::kUInt8);
  for (int64_t offset = 0; offset < n; offset += chunk_bytes) {
    const int64_t len = std::min(chunk_bytes, n - offset);
    torch::Tensor chunk = host.narrow(0, 0, len);
    if (rank() == root) {
      in.read(reinterpret_cast<char*>(chunk.data_ptr<uint8_t>()), len);
      SCAL3R_THROW_CHECK(in.gcount() == len) << path.string() << ": short read";
    }
    torch::Tensor data = chunk.to(impl_->device);
    Broadcast({data}, root);
    if (rank() != root) {
      const torch::Tensor back = data.cpu();
      out.write(reinterpret_cast<const char*>(back.data_ptr<uint8_t>()), len);
    }
  }
  if (rank() != root) {
    out.close();
    SCAL3R_THROW_CHECK(out.good()) << partial.string() << ": write failed";
    std::filesystem::rename(partial, copy);
  }
}

void ProcessGroup::CheckPeers() {
  for (int r = 0; r < world_size(); ++r) {
    if (r == rank()) continue;
    const std::string key = "error/" + std::to_string(r);
    if (Has(key)) throw GroupError(impl_->Who() + ": rank " + std::to_string(r) + " ended with an error: " + Get(key));
  }
}

int64_t ProcessGroup::Add(const std::string& key, int64_t delta) {
  return impl_->Guarded("store add '" + key + "'", [&] { return impl_->store->add(key, delta); });
}

void ProcessGroup::Set(const std::string& key, const std::string& value) {
  impl_->Guarded("store set '" + key + "'", [&] { impl_->store->set(key, Bytes(value)); });
}

std::string ProcessGroup::Get(const std::string& key) {
  return impl_->Guarded("store get '" + key + "'", [&] { return String(impl_->store->get(key)); });
}

bool ProcessGroup::Has(const std::string& key) {
  return impl_->Guarded("store check '" + key + "'", [&] { return impl_->store->check({key}); });
}

void ProcessGroup::WaitForAll(const std::string& name) {
  const std::string key = "arrived/" + name;
  Add(key, 1);
  const int n = world_size();
  std::vector<int64_t> beats(static_cast<size_t>(n), -1);
  std::vector<Clock::time_point> moved(static_cast<size_t>(n), Clock::now());
  while (Add(key, 0) < n) {
    std::this_thread::sleep_for(Millis(kHeartbeatPeriodS));
    const auto now = Clock::now();
    CheckPeers();
    for (int r = 0; r < n; ++r) {
      if (r == rank()) continue;
      const int64_t b = Add("heartbeat/" + std::to_string(r), 0);
      if (b != beats[static_cast<size_t>(r)]) {
        beats[static_cast<size_t>(r)] = b;
        moved[static_cast<size_t>(r)] = now;
      } else if (std::chrono::duration<double>(now - moved[static_cast<size_t>(r)]).count() > kStalledS) {
        throw GroupError(impl_->Who() + ": waiting at '" + name + "': rank " + std::to_string(r) +
                         " has stopped (no heartbeat for " + std::to_string(static_cast<int>(kStalledS)) +
                         " s: died, was killed or stopped)");
      }
    }
  }
}

void ProcessGroup::ReportError(const std::string& what) {
  try {
    impl_->store->set("error/" + std::to_string(rank()), Bytes(what));
  } catch (const std::exception&) {
    return;  // best effort: the store may be what failed
  }
  if (rank() == 0 && world_size() > 1) {
    // Rank 0 hosts the store: close the collectives' connections, so that the others fail now,
    // and keep the store up until each has read why (or stopped), at most a minute.
    impl_->group.reset();
    const auto start = Clock::now();
    std::vector<int64_t> beats(static_cast<size_t>(world_size()), -1);
    std::vector<Clock::time_point> moved(static_cast<size_t>(world_size()), start);
    while (std::chrono::duration<double>(Clock::now() - start).count() < std::min(60.0, impl_->options.timeout_s)) {
      bool waiting = false;  // for a rank that has not read the error and still beats
      try {
        for (int r = 1; r < world_size(); ++r) {
          if (impl_->store->check({"diagnosed/" + std::to_string(r)})) continue;
          const int64_t b = impl_->store->add("heartbeat/" + std::to_string(r), 0);
          if (b != beats[static_cast<size_t>(r)]) {
            beats[static_cast<size_t>(r)] = b;
            moved[static_cast<size_t>(r)] = Clock::now();
          }
          if (std::chrono::duration<double>(Clock::now() - moved[static_cast<size_t>(r)]).count() < kStalledS) waiting = true;
        }
      } catch (const std::exception&) {
        return;
      }
      if (!waiting) return;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
}

void ProcessGroup::Finish() {
  WaitForAll("finish");
  // Rank 0 hosts the store: it leaves after the others have seen that everyone arrived.
  if (rank() != 0) {
    Add("left", 1);
    return;
  }
  const auto start = Clock::now();
  while (Add("left", 0) < world_size() - 1 &&
         std::chrono::duration<double>(Clock::now() - start).count() < std::min(impl_->options.timeout_s, 30.0)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

}  // namespace dist
}  // namespace scal3r
