// covor-uwb-fit: fits the UWB error model to real ranges with ground truth and
// writes it as JSON (read by the simulator and the fusion).
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include "covor/ranging/uwb_fit.h"

using namespace covor::ranging;

namespace {
const char* kUsage = R"(usage: covor-uwb-fit [--lias DIR --fit RUN [--validate RUN]] [--murp TRIAL_DIR ...] [--out FILE]
  --lias DIR       LIAS-CUHKSZ planar dataset folder (anchors.csv, dynamic/...)
  --fit RUN        run to fit on: mid or fast
  --validate RUN   run to validate the fit on
  --murp DIR       a MURP trial folder of parsed inter-robot windows (repeatable)
  --out FILE       model JSON (default: uwb_model.json)
)";

nlohmann::json toJson(const UwbFit& f) {
  nlohmann::json links = nlohmann::json::object();
  for (const auto& [k, v] : f.links) links[k] = {{"median_bias", v.median_bias}, {"sigma", v.sigma}, {"n", v.n}};
  return {{"samples", f.n},
          {"true_range_m", {f.d_min, f.d_max}},
          {"error", {{"mean", f.mean_err}, {"median", f.median_err}, {"std", f.std_err}}},
          {"b0", f.b0},
          {"b_dist", f.b_dist},
          {"sigma", f.sigma},
          {"sigma_pooled", f.sigma_pooled},
          {"eta_sigma", f.eta_sigma},
          {"outlier_fraction", f.outlier_fraction},
          {"outlier_k_sigma", f.outlier_k},
          {"multipath", {{"tau_s", f.multipath_tau}, {"sigma_m", f.multipath_sigma_m}, {"sigma_rw", f.multipath_sigma_rw}}},
          {"links", links}};
}

void print(const char* name, const UwbFit& f) {
  std::printf("%-12s n=%-7zu d=[%.2f, %.2f] m  err mean %.3f median %.3f std %.3f | bias %.3f + %.4f d | "
              "sigma %.3f (pooled %.3f, white %.3f) | outliers %.2f%% | multipath tau %.2f s sigma_m %.3f m\n",
              name, f.n, f.d_min, f.d_max, f.mean_err, f.median_err, f.std_err, f.b0, f.b_dist, f.sigma,
              f.sigma_pooled, f.eta_sigma, 100 * f.outlier_fraction, f.multipath_tau, f.multipath_sigma_m);
}
}  // namespace

int main(int argc, char** argv) {
  std::string lias, fit_run, val_run, out = "uwb_model.json";
  std::vector<std::string> murp;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "covor-uwb-fit: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--lias") lias = next();
    else if (a == "--fit") fit_run = next();
    else if (a == "--validate") val_run = next();
    else if (a == "--murp") murp.push_back(next());
    else if (a == "--out") out = next();
    else if (a == "-h" || a == "--help") { std::cout << kUsage; return 0; }
    else { std::fprintf(stderr, "covor-uwb-fit: unknown option '%s'\n%s", a.c_str(), kUsage); return 2; }
  }
  if (lias.empty() && murp.empty()) {
    std::fprintf(stderr, "%s", kUsage);
    return 2;
  }
  try {
    nlohmann::json j;
    if (!lias.empty()) {
      if (fit_run.empty()) fit_run = "mid";
      const auto fit_data = readLiasRun(lias, fit_run);
      const UwbFit f = fitUwbModel(fit_data.obs);
      print(("lias " + fit_run).c_str(), f);
      j["model"] = toJson(f);
      j["model"]["source"] = "LIAS-CUHKSZ planar, run " + fit_run;
      if (!val_run.empty()) {
        const auto val_data = readLiasRun(lias, val_run);
        const UwbFit v = fitUwbModel(val_data.obs);
        print(("lias " + val_run).c_str(), v);
        const double pred = predictedMedianBias(f, val_data.obs);
        const double sigma_ratio = f.sigma / v.sigma;
        std::printf("validation on %s: predicted median bias %.3f m, measured %.3f m (diff %.3f m); "
                    "sigma fit %.3f / measured %.3f = %.2f\n",
                    val_run.c_str(), pred, v.median_err, pred - v.median_err, f.sigma, v.sigma, sigma_ratio);
        j["validation"] = {{"run", val_run},
                           {"measured", toJson(v)},
                           {"predicted_median_bias", pred},
                           {"measured_median_bias", v.median_err},
                           {"median_bias_diff", pred - v.median_err},
                           {"sigma_ratio", sigma_ratio}};
      }
    }
    for (const auto& d : murp) {
      const auto obs = readMurpTrial(d);
      const UwbFit f = fitUwbModel(obs);
      print(("murp " + d.substr(d.find_last_of('/') + 1)).c_str(), f);
      j["murp"][d] = toJson(f);
      j["murp"][d]["note"] = "1-s window means of inter-robot ranges (not single measurements)";
    }
    std::ofstream o(out);
    if (!o) throw std::runtime_error(out + ": cannot write");
    o << j.dump(2) << '\n';
    std::printf("wrote %s\n", out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "covor-uwb-fit: %s\n", e.what());
    return 1;
  }
  return 0;
}
