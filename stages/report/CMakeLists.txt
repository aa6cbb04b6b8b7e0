# report_episode + report stages: the dataset validation report (schemas/report).
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
giftprep_library(giftprep_report
  SOURCES report_options.cc measure.cc checks.cc html.cc thumbnail.cc report_html.cc
    report_stage.cc
  PUBLIC_DEPS giftprep_pipeline
  PRIVATE_DEPS giftprep_episode giftprep_affordance giftprep_goal_masks giftprep_teacher_features
    giftprep_cache nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs
    Threads::Threads)
