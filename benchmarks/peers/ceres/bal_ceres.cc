// Ceres Solver peer of `benchmarks --bin bal`: solves a BAL problem with the Snavely
// reprojection error (automatic differentiation) and prints one JSON line.
//
//   bal_ceres FILE [--linear-solver sparse-schur|iterative-schur|dense-schur|sparse-cholesky|dense-qr]
//                  [--threads N] [--max-iterations N] [--dogleg] [--quiet]
//
// Tolerances are Ceres' defaults (function 1e-6, gradient 1e-10, parameter 1e-8), as in ours.
// ITERATIVE_SCHUR uses the SCHUR_JACOBI preconditioner. Points are eliminated first (ordering
// group 0), cameras second, as in Ceres' examples/bundle_adjuster.cc.

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace {

struct BalData {
  int num_cameras = 0, num_points = 0, num_observations = 0;
  std::vector<int> camera_index, point_index;
  std::vector<double> observations;  // 2 per observation
  std::vector<double> parameters;    // 9 per camera, then 3 per point
  double* camera(int i) { return parameters.data() + 9 * i; }
  double* point(int i) { return parameters.data() + 9 * num_cameras + 3 * i; }
};

bool ReadBal(const char* path, BalData* d) {
  std::FILE* f = std::fopen(path, "r");
  if (!f) return false;
  bool ok = std::fscanf(f, "%d %d %d", &d->num_cameras, &d->num_points, &d->num_observations) == 3 &&
            d->num_cameras > 0 && d->num_points > 0 && d->num_observations >= 0;
  if (ok) {
    d->camera_index.resize(d->num_observations);
    d->point_index.resize(d->num_observations);
    d->observations.resize(2 * d->num_observations);
    for (int i = 0; ok && i < d->num_observations; ++i) {
      ok = std::fscanf(f, "%d %d %lf %lf", &d->camera_index[i], &d->point_index[i],
                       &d->observations[2 * i], &d->observations[2 * i + 1]) == 4 &&
           d->camera_index[i] >= 0 && d->camera_index[i] < d->num_cameras &&
           d->point_index[i] >= 0 && d->point_index[i] < d->num_points;
    }
    d->parameters.resize(9 * d->num_cameras + 3 * d->num_points);
    for (size_t i = 0; ok && i < d->parameters.size(); ++i) {
      ok = std::fscanf(f, "%lf", &d->parameters[i]) == 1;
    }
  }
  std::fclose(f);
  return ok;
}

// Residual: P = R(w) X + t, p = -P.xy / P.z, r = f (1 + k1 |p|^2 + k2 |p|^4) p - observed.
struct SnavelyReprojectionError {
  SnavelyReprojectionError(double x, double y) : observed_x(x), observed_y(y) {}

  template <typename T>
  bool operator()(const T* const camera, const T* const point, T* residuals) const {
    T p[3];
    ceres::AngleAxisRotatePoint(camera, point, p);
    p[0] += camera[3];
    p[1] += camera[4];
    p[2] += camera[5];
    const T xp = -p[0] / p[2];
    const T yp = -p[1] / p[2];
    const T r2 = xp * xp + yp * yp;
    const T distortion = T(1.0) + r2 * (camera[7] + camera[8] * r2);
    residuals[0] = camera[6] * distortion * xp - observed_x;
    residuals[1] = camera[6] * distortion * yp - observed_y;
    return true;
  }

  static ceres::CostFunction* Create(double x, double y) {
    return new ceres::AutoDiffCostFunction<SnavelyReprojectionError, 2, 9, 3>(
        new SnavelyReprojectionError(x, y));
  }

  double observed_x, observed_y;
};

double PeakMemoryMb() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmHWM:", 0) == 0) {
      std::istringstream in(line.substr(6));
      double kb = 0;
      in >> kb;
      return kb * 1024.0 / 1e6;
    }
  }
  return -1.0;
}

void Usage() {
  std::fprintf(stderr,
               "usage: bal_ceres FILE [--linear-solver sparse-schur|iterative-schur|dense-schur|"
               "sparse-cholesky|dense-qr] [--threads N] [--max-iterations N] [--dogleg] [--quiet]\n");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    Usage();
    return 2;
  }
  const char* file = nullptr;
  std::string solver = "sparse-schur";
  int threads = 1, max_iterations = 50;
  bool dogleg = false, quiet = false;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto value = [&](const char* name) -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", name);
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--linear-solver") solver = value("--linear-solver");
    else if (a == "--threads") threads = std::atoi(value("--threads"));
    else if (a == "--max-iterations") max_iterations = std::atoi(value("--max-iterations"));
    else if (a == "--dogleg") dogleg = true;
    else if (a == "--quiet") quiet = true;
    else if (!a.empty() && a[0] == '-') { Usage(); return 2; }
    else file = argv[i];
  }
  if (!file || threads < 1 || max_iterations < 0) {
    Usage();
    return 2;
  }

  BalData data;
  if (!ReadBal(file, &data)) {
    std::fprintf(stderr, "%s: cannot read BAL file\n", file);
    return 1;
  }

  ceres::Problem problem;
  for (int i = 0; i < data.num_observations; ++i) {
    problem.AddResidualBlock(
        SnavelyReprojectionError::Create(data.observations[2 * i], data.observations[2 * i + 1]),
        nullptr, data.camera(data.camera_index[i]), data.point(data.point_index[i]));
  }

  ceres::Solver::Options options;
  options.max_num_iterations = max_iterations;
  options.num_threads = threads;
  options.minimizer_progress_to_stdout = !quiet;
  options.function_tolerance = 1e-6;
  options.gradient_tolerance = 1e-10;
  options.parameter_tolerance = 1e-8;
  options.trust_region_strategy_type = dogleg ? ceres::DOGLEG : ceres::LEVENBERG_MARQUARDT;
  if (solver == "sparse-schur") {
    options.linear_solver_type = ceres::SPARSE_SCHUR;
  } else if (solver == "dense-schur") {
    options.linear_solver_type = ceres::DENSE_SCHUR;
  } else if (solver == "iterative-schur") {
    options.linear_solver_type = ceres::ITERATIVE_SCHUR;
    options.preconditioner_type = ceres::SCHUR_JACOBI;
  } else if (solver == "sparse-cholesky") {
    options.linear_solver_type = ceres::SPARSE_NORMAL_CHOLESKY;
  } else if (solver == "dense-qr") {
    options.linear_solver_type = ceres::DENSE_QR;
  } else {
    std::fprintf(stderr, "unknown linear solver %s\n", solver.c_str());
    return 2;
  }
  if (solver.find("schur") != std::string::npos) {
    auto ordering = std::make_shared<ceres::ParameterBlockOrdering>();
    for (int i = 0; i < data.num_points; ++i) ordering->AddElementToGroup(data.point(i), 0);
    for (int i = 0; i < data.num_cameras; ++i) ordering->AddElementToGroup(data.camera(i), 1);
    options.linear_solver_ordering = ordering;
  }

  ceres::Solver::Summary summary;
  ceres::Solve(options, &problem, &summary);
  if (!quiet) std::printf("%s\n", summary.FullReport().c_str());

  std::printf(
      "{\"solver\":\"ceres\",\"ceres_version\":\"%s\",\"problem\":\"%s\",\"num_cameras\":%d,"
      "\"num_points\":%d,\"num_observations\":%d,\"linear_solver\":\"%s\",\"threads\":%d,"
      "\"initial_cost\":%.17g,\"final_cost\":%.17g,\"iterations\":%d,\"total_time_s\":%.9g,"
      "\"minimizer_time_s\":%.9g,\"linear_solver_time_s\":%.9g,\"jacobian_evaluation_time_s\":%.9g,"
      "\"termination\":\"%s\",\"peak_memory_mb\":%.3f}\n",
      CERES_VERSION_STRING, file, data.num_cameras, data.num_points, data.num_observations,
      solver.c_str(), threads, summary.initial_cost, summary.final_cost,
      summary.num_successful_steps + summary.num_unsuccessful_steps, summary.total_time_in_seconds,
      summary.minimizer_time_in_seconds, summary.linear_solver_time_in_seconds, summary.jacobian_evaluation_time_in_seconds,
      ceres::TerminationTypeToString(summary.termination_type), PeakMemoryMb());
  return summary.IsSolutionUsable() ? 0 : 1;
}
