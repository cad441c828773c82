// dist::ProcessGroup with real processes on loopback (Gloo, TCPStore): each case forks its ranks
// (the parent runs no libtorch work before forking), every rank checks its own results and exits 0
// only when they hold; the parent asserts every rank's exit code and the elapsed time where a
// failure must end a rank in bounded time.
#include "scal3r/dist/process_group.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <functional>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>

#include <gtest/gtest.h>

#include "scal3r/util/logging.h"
#include "scal3r/util/net_util.h"

namespace scal3r {
namespace dist {
namespace {

// In a rank: a failed expectation ends the process with 1 and a message.
#define RANK_CHECK(cond)                                                                  \
  do {                                                                                    \
    if (!(cond)) {                                                                        \
      std::fprintf(stderr, "rank check failed at line %d: %s\n", __LINE__, #cond);       \
      std::fflush(stderr);                                                                \
      _exit(1);                                                                           \
    }                                                                                     \
  } while (0)

struct Ranks {
  std::vector<pid_t> pids;
  // Exit codes (-signal for a killed rank), waiting at most `seconds` for each.
  std::vector<int> Wait(double seconds) {
    std::vector<int> codes;
    const auto start = std::chrono::steady_clock::now();
    for (pid_t p : pids) {
      int status = 0;
      while (waitpid(p, &status, WNOHANG) == 0) {
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() > seconds) {
          kill(p, SIGKILL);
          waitpid(p, &status, 0);
          codes.push_back(-1000);  // did not end in time
          goto next;
        }
        usleep(20000);
      }
      codes.push_back(WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status));
    next:;
    }
    return codes;
  }
};

// Forks `n` ranks running body(options of that rank); the body's return is the rank's exit code.
Ranks Spawn(int n, int port, double timeout_s, const std::function<int(const DistOptions&)>& body,
            const std::vector<int>& which = {}) {
  Ranks ranks;
  for (int r = 0; r < n; ++r) {
    if (!which.empty() && std::find(which.begin(), which.end(), r) == which.end()) continue;
    const pid_t pid = fork();
    if (pid == 0) {
      torch::set_num_threads(1);
      DistOptions o;
      o.rank = r;
      o.world_size = n;
      o.master_port = port;
      o.timeout_s = timeout_s;
      int code = 1;
      try {
        code = body(o);
      } catch (const std::exception& e) {
        std::fprintf(stderr, "rank %d: unexpected exception: %s\n", r, e.what());
      }
      std::fflush(stderr);
      _exit(code);
    }
    ranks.pids.push_back(pid);
  }
  return ranks;
}

double Since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

TEST(ProcessGroupTest, CollectivesAndTheStoreQueueOnThreeRanks) {
  Ranks ranks = Spawn(3, FreeLoopbackPort(), 60.0, [](const DistOptions& o) {
    auto g = ProcessGroup::Create(o, torch::kCPU);
    RANK_CHECK(g->rank() == o.rank && g->world_size() == 3 && g->backend() == "gloo");
    const double r = o.rank;
    // Broadcast from rank 1 over mixed dtypes and several buckets (64 bytes each).
    std::vector<torch::Tensor> b{torch::full({3, 5}, r), torch::full({7}, r + 10.0),
                                 torch::full({4}, static_cast<int64_t>(o.rank), torch::kInt64)};
    g->Broadcast(b, /*root=*/1, /*bucket_bytes=*/64);
    RANK_CHECK(torch::all(b[0] == 1.0).item<bool>() && torch::all(b[1] == 11.0).item<bool>());
    RANK_CHECK(torch::all(b[2] == 1).item<bool>());
    // Mean over the ranks (0, 1, 2 -> 1; r^2 -> 5/3), in place, bucketed.
    std::vector<torch::Tensor> m{torch::full({100}, r), torch::full({2, 3}, r * r)};
    const double seconds = g->AllReduceMean(m, /*bucket_bytes=*/128);
    RANK_CHECK(seconds >= 0.0);
    RANK_CHECK(torch::allclose(m[0], torch::full({100}, 1.0)));
    RANK_CHECK(torch::allclose(m[1], torch::full({2, 3}, 5.0 / 3.0)));
    torch::Tensor s = torch::full({2}, r + 1);
    g->AllReduceSum(s);
    RANK_CHECK(torch::all(s == 6.0).item<bool>());
    // Bytes from rank 2.
    const std::vector<uint8_t> mine = {static_cast<uint8_t>(o.rank), 7, 8};
    RANK_CHECK((g->BroadcastBytes(mine, 2) == std::vector<uint8_t>{2, 7, 8}));
    // A file from rank 0, streamed in chunks of 7 bytes.
    const std::string dir = "/tmp/scal3r_pg_test_" + std::to_string(o.master_port);
    std::filesystem::create_directories(dir);
    if (o.rank == 0) std::ofstream(dir + "/src.bin") << "0123456789abcdefghijklmnopqrstuvwxyz";
    const std::string copy = dir + "/copy" + std::to_string(o.rank) + ".bin";
    g->BroadcastFile(dir + "/src.bin", copy, 0, /*chunk_bytes=*/7);
    if (o.rank != 0) {
      std::ifstream in(copy);
      std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      RANK_CHECK(content == "0123456789abcdefghijklmnopqrstuvwxyz");
    }
    // A work queue on the store's counter: 20 items, each taken once.
    std::string taken;
    for (int64_t k; (k = g->Add("queue", 1) - 1) < 20;) taken += std::to_string(k) + ",";
    g->Set("taken/" + std::to_string(o.rank), taken);
    g->WaitForAll("queued");
    if (o.rank == 0) {
      std::multiset<int> all;
      for (int q = 0; q < 3; ++q) {
        std::string t = g->Get("taken/" + std::to_string(q));
        for (size_t p; (p = t.find(',')) != std::string::npos; t.erase(0, p + 1)) all.insert(std::stoi(t.substr(0, p)));
      }
      RANK_CHECK(all.size() == 20u);
      for (int k = 0; k < 20; ++k) RANK_CHECK(all.count(k) == 1u);
    }
    g->Barrier();
    if (o.rank == 0) std::filesystem::remove_all(dir);
    g->Finish();
    return 0;
  });
  EXPECT_EQ(ranks.Wait(120.0), (std::vector<int>{0, 0, 0}));
}

TEST(ProcessGroupTest, AKilledRankEndsTheOthersNamingIt) {
  const auto start = std::chrono::steady_clock::now();
  Ranks ranks = Spawn(2, FreeLoopbackPort(), 600.0, [](const DistOptions& o) {
    auto g = ProcessGroup::Create(o, torch::kCPU);
    std::vector<torch::Tensor> t{torch::ones({1000})};
    g->AllReduceMean(t);
    if (o.rank == 1) raise(SIGKILL);
    try {
      for (int i = 0; i < 100; ++i) {
        g->AllReduceMean(t);
        usleep(100000);
      }
    } catch (const GroupError& e) {
      const std::string m = e.what();
      std::fprintf(stderr, "rank 0 saw: %s\n", m.c_str());
      RANK_CHECK(m.find("rank 0 of 2: all-reduce failed") != std::string::npos);
      RANK_CHECK(m.find("rank 1 has stopped") != std::string::npos);
      return 0;
    }
    return 1;
  });
  // Gloo sees the closed connection at once; the diagnosis takes 3 s: far below the 600 s timeout.
  EXPECT_EQ(ranks.Wait(60.0), (std::vector<int>{0, -SIGKILL}));
  EXPECT_LT(Since(start), 40.0);
}

TEST(ProcessGroupTest, ARankThatFailedIsQuotedByTheOthers) {
  Ranks ranks = Spawn(2, FreeLoopbackPort(), 600.0, [](const DistOptions& o) {
    auto g = ProcessGroup::Create(o, torch::kCPU);
    std::vector<torch::Tensor> t{torch::ones({10})};
    if (o.rank == 1) {
      g->ReportError("data/P003/pose_left.txt: 9 poses for 10 images");
      return 2;
    }
    try {
      g->AllReduceMean(t);
    } catch (const GroupError& e) {
      const std::string m = e.what();
      RANK_CHECK(m.find("rank 1 ended with an error: data/P003/pose_left.txt: 9 poses for 10 images") != std::string::npos);
      return 0;
    }
    return 1;
  });
  EXPECT_EQ(ranks.Wait(60.0), (std::vector<int>{0, 2}));
}

// Between long pieces of work without collectives (a benchmark's sequences), CheckPeers sees
// another rank's published error.
TEST(ProcessGroupTest, CheckPeersSeesAnotherRanksError) {
  Ranks ranks = Spawn(2, FreeLoopbackPort(), 600.0, [](const DistOptions& o) {
    auto g = ProcessGroup::Create(o, torch::kCPU);
    if (o.rank == 1) {
      g->ReportError("sequences/05: no frames");
      return 2;
    }
    for (int i = 0; i < 200; ++i) {
      try {
        g->CheckPeers();
      } catch (const GroupError& e) {
        RANK_CHECK(std::string(e.what()) == "rank 0 of 2: rank 1 ended with an error: sequences/05: no frames");
        return 0;
      }
      usleep(50000);
    }
    return 1;
  });
  EXPECT_EQ(ranks.Wait(60.0), (std::vector<int>{0, 2}));
}

TEST(ProcessGroupTest, ARankThatStopsBeforeAWaitIsNamed) {
  const auto start = std::chrono::steady_clock::now();
  Ranks ranks = Spawn(3, FreeLoopbackPort(), 600.0, [](const DistOptions& o) {
    auto g = ProcessGroup::Create(o, torch::kCPU);
    if (o.rank == 2) raise(SIGKILL);
    try {
      g->WaitForAll("done");
    } catch (const GroupError& e) {
      const std::string m = e.what();
      RANK_CHECK(m.find("waiting at 'done': rank 2 has stopped") != std::string::npos);
      if (o.rank == 0) sleep(3);  // the store stays up until rank 1 has seen the same
      return 0;
    }
    return 1;
  });
  EXPECT_EQ(ranks.Wait(60.0), (std::vector<int>{0, 0, -SIGKILL}));
  EXPECT_LT(Since(start), 30.0);
}

TEST(ProcessGroupTest, ARendezvousWithAMissingRankTimesOut) {
  const int port = FreeLoopbackPort();
  const auto start = std::chrono::steady_clock::now();
  Ranks ranks = Spawn(
      2, port, 2.0,
      [port](const DistOptions& o) {
        try {
          auto g = ProcessGroup::Create(o, torch::kCPU);
        } catch (const GroupError& e) {
          const std::string m = e.what();
          std::fprintf(stderr, "rank 0 saw: %s\n", m.c_str());
          RANK_CHECK(m.find("rank 0 of 2: rendezvous at 127.0.0.1:" + std::to_string(port) + " failed") != std::string::npos);
          RANK_CHECK(m.find("rank 1 never joined") != std::string::npos);
          return 0;
        }
        return 1;
      },
      /*which=*/{0});
  EXPECT_EQ(ranks.Wait(60.0), (std::vector<int>{0}));
  EXPECT_LT(Since(start), 30.0);
}

TEST(ProcessGroupTest, EnvironmentAndBackendErrorsNameTheValue) {
  DistOptions o;
  setenv("WORLD_SIZE", "4", 1);
  setenv("RANK", "3", 1);
  setenv("MASTER_ADDR", "10.0.0.7", 1);
  setenv("MASTER_PORT", "29555", 1);
  ReadDistEnvironment(&o);
  EXPECT_EQ(o.world_size, 4);
  EXPECT_EQ(o.rank, 3);
  EXPECT_EQ(o.master_addr, "10.0.0.7");
  EXPECT_EQ(o.master_port, 29555);
  setenv("RANK", "three", 1);
  try {
    ReadDistEnvironment(&o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("RANK='three'"), std::string::npos) << e.what();
  }
  setenv("RANK", "0", 1);
  setenv("MASTER_PORT", "70000", 1);
  EXPECT_THROW(ReadDistEnvironment(&o), Error);
  for (const char* v : {"WORLD_SIZE", "RANK", "MASTER_ADDR", "MASTER_PORT"}) unsetenv(v);
  DistOptions d;
  EXPECT_EQ(ResolveBackend(d, torch::kCPU), "gloo");
  d.backend = "mpi";
  EXPECT_THROW(ResolveBackend(d, torch::kCPU), Error);
  d.backend = "nccl";
  if (!HaveNccl()) {
    try {
      ResolveBackend(d, torch::kCPU);
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("has no NCCL"), std::string::npos) << e.what();
    }
  }
  DistOptions bad;
  bad.world_size = 2;
  bad.rank = 2;
  EXPECT_THROW(ProcessGroup::Create(bad, torch::kCPU), Error);
}

}  // namespace
}  // namespace dist
}  // namespace scal3r
